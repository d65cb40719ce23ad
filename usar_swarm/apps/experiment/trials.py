"""Trials of an experiment: the matrix expanded, filtered, and turned into run configs.

Expansion is pure (config in, list of trials out) so that the trial list, its order and its
seeds can be checked without launching anything (``--dry-run``, the unit tests).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from usar_swarm.apps.experiment.config import ExperimentConfig
from usar_swarm.base.config.loader import ConfigError
from usar_swarm.base.config.models import Config
from usar_swarm.base.config.profiles import load_config_with_profile


@dataclass(frozen=True)
class Trial:
    """One run of the matrix."""

    index: int
    world: str
    robots: int
    start: str
    profile: str
    seed: int
    time_limit_s: float
    base_config: Path
    variant: str = ""  # one of the experiment's variants ("" without variants)

    @property
    def id(self) -> str:
        """Folder name and results key: stable across reruns, so a rerun finds its trials."""
        tag = f"{self.profile}-{self.variant}" if self.variant else self.profile
        return f"{tag}-w{self.world}-r{self.robots}-{self.start}-s{self.seed}"

    @property
    def label(self) -> str:
        """The table the trial's cell is in: its profile, and variant if any."""
        return cell_label(self.profile, self.variant)

    @property
    def cell(self) -> tuple[str, str, int]:
        """The table cell the trial belongs to (starts are averaged within a cell)."""
        return (self.label, self.world, self.robots)

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "id": self.id, "base_config": str(self.base_config)}


def cell_label(profile: str, variant: str | None) -> str:
    """``profile`` or ``profile/variant``: the table a cell is in."""
    return f"{profile}/{variant}" if variant else profile


# A seed rule maps (base seed, start index, trial index) to a trial's run.seed.
SeedRuleFn = Callable[[int, int, int], int]
SEED_RULES: dict[str, SeedRuleFn] = {
    "same_world": lambda base, start_i, trial_i: base,
    "per_start": lambda base, start_i, trial_i: base + start_i,
    "per_trial": lambda base, start_i, trial_i: base + trial_i,
}


def expand(exp: ExperimentConfig) -> list[Trial]:
    """Every trial of the matrix, profile by profile, row by row, team size, then start."""
    rule = SEED_RULES[exp.seed.rule]
    trials: list[Trial] = []
    for profile in exp.profiles:
        for variant in list(exp.variants) or [""]:
            for world in exp.rows_of(profile):
                entry = exp.worlds[world]
                for robots in exp.robots:
                    for start_i, start in enumerate(exp.starts):
                        index = len(trials)
                        trials.append(
                            Trial(
                                index=index,
                                world=world,
                                robots=robots,
                                start=start,
                                profile=profile,
                                seed=rule(exp.seed.base, start_i, index),
                                time_limit_s=entry.time_limit_s,
                                base_config=entry.config,
                                variant=variant,
                            )
                        )
    return trials


FILTER_KEYS = ("world", "robots", "start", "profile", "seed", "variant")


def parse_filter(text: str | None) -> dict[str, set[str]]:
    """``world=20,robots=3`` to {key: allowed values}; a repeated key widens
    (``world=20,world=30``), different keys narrow."""
    out: dict[str, set[str]] = {}
    for part in (text or "").split(","):
        part = part.strip()
        if not part:
            continue
        key, sep, value = part.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not value:
            keys = ", ".join(FILTER_KEYS)
            raise ConfigError(f"--only {part!r}: expected KEY=VALUE (keys: {keys})")
        if key not in FILTER_KEYS:
            close = difflib.get_close_matches(key, FILTER_KEYS, n=1)
            hint = (
                f" (did you mean '{close[0]}'?)"
                if close
                else (f" (keys: {', '.join(FILTER_KEYS)})")
            )
            raise ConfigError(f"--only {part!r}: unknown key '{key}'{hint}")
        out.setdefault(key, set()).add(value)
    return out


def select(trials: Iterable[Trial], only: dict[str, set[str]]) -> list[Trial]:
    """The trials whose fields match every key of the filter."""
    return [t for t in trials if all(str(getattr(t, k)) in v for k, v in only.items())]


def select_any(trials: Iterable[Trial], filters: Iterable[str] | None) -> list[Trial]:
    """The trials matching any of the ``--only`` filters (all trials for none), in matrix
    order."""
    trials = list(trials)
    parsed = [parse_filter(f) for f in filters or ()] or [{}]
    picked = {t.id for f in parsed for t in select(trials, f)}
    return [t for t in trials if t.id in picked]


def trial_overrides(exp: ExperimentConfig, trial: Trial, *, run_dir: Path) -> dict[str, Any]:
    """Dotted overrides of one trial: the experiment's, then what the trial itself fixes."""
    return {
        **exp.overrides,
        **exp.variants.get(trial.variant, {}),
        "run.name": trial.id,
        "run.seed": trial.seed,
        "run.duration_s": trial.time_limit_s,
        "run.until_coverage": exp.coverage_target,
        "run.out_dir": str(run_dir.parent),
        "robots.count": trial.robots,
        "robots.start": trial.start,
    }


def trial_config(exp: ExperimentConfig, trial: Trial, *, run_dir: Path) -> Config:
    """The trial's run config: base file < profile < experiment overrides < trial fields.

    A config error is reported against the experiment file too, since its overrides may be
    the cause.
    """
    try:
        return load_config_with_profile(
            trial.base_config,
            profile=trial.profile,
            overrides=trial_overrides(exp, trial, run_dir=run_dir),
        )
    except ConfigError as exc:
        raise ConfigError(f"{exp.source_file}: trial {trial.id}:\n{exc}") from exc
