"""Benchmarks that print figures (not timed in CI): ``python -m bench`` runs them all into one table."""
