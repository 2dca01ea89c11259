"""Entry point: the launcher (`mrta launch`, `mrta router`) and the process supervisor it shares with benchmarks and tests."""
