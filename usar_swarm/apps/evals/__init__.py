"""Evaluations run the way a user runs the simulator: real processes, printed figures."""
