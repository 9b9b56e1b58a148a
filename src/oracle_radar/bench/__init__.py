"""Benchmarks: accuracy studies against the paper's tables, and speed."""
