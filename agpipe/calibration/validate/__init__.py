"""Held-out validation of the calibrated energy model: leave-one-run-out and ``--holdout``."""
