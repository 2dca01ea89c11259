"""Entry point: benchmarks that print their figures and PASS/MISS (`mrta bench solver|run|loop`)."""
