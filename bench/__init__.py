"""Benchmarks for issue 2: `make bench` (`python -m bench`) prints a table and writes RESULTS.md.

Every row is measured against a baseline timed in the same run, as the median of several
repeats; the machine is small and shared, so the ratios are what the targets judge.
"""
