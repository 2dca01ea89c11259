"""Shared runtime, runs and their results: the embedded run, trace.csv, summary.json, plots, Rerun recordings."""
