"""Metrics computed against ground truth: coverage, and later ATE and map accuracy."""
