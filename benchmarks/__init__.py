"""Measured speed against baselines; run all with `make bench` (python -m benchmarks)."""
