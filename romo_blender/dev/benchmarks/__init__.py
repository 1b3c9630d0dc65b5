"""Benchmarks: one module per measured stage, each with a ``bench_*`` function."""
