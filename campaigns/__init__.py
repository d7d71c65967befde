"""Batch disturbance-robustness campaigns."""
