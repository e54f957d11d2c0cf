"""Benchmarks: scripts that print tables (``python -m eval.bench.<name>``)."""
