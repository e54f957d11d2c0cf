"""Benchmarks that print tables: ``python -m eval.bench.<stage>``."""
