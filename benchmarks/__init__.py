"""jaxstrain benchmarks: speed and scaling against baselines, measured in one run.

Run `python -m benchmarks` (or `python benchmarks/run.py`); `--quick` for small
sizes, `--only NAME` for one benchmark, `--out DIR` for the results folder
(default `benchmarks/results/`, git-ignored). Each run prints a table and
writes `results.json` and `scaling.png`.

Every figure is a median over repeats after a warm-up call, synchronised with
`block_until_ready`, and taken in the same run as its baselines; ratios
(`baseline time / jaxstrain time`) are what carries over between machines.
Not part of the default test run (only `tests/test_benchmarks.py`, at tiny sizes).
"""
