"""Benchmarks that print tables: ``python -m eval.bench.<name>``."""
