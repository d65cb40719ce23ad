"""Experiments: a matrix of runs (world sizes x team sizes x starts x profiles), run in parallel,
resumable, reported beside a reference table (``usar-swarm experiment``)."""

from usar_swarm.apps.experiment.config import ExperimentConfig, load_experiment
from usar_swarm.apps.experiment.trials import Trial, expand, parse_filter, select, select_any

__all__ = [
    "ExperimentConfig",
    "Trial",
    "expand",
    "load_experiment",
    "parse_filter",
    "select",
    "select_any",
]
