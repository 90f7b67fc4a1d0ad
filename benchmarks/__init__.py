"""Benchmarks: `python -m benchmarks [--quick] [--out FILE]` (see README, Performance)."""
