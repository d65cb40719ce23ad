"""Experiment config: a matrix of runs (world sizes x team sizes x starts x profiles).

An experiment file names one base run config per world size and says which team sizes, starts
and profiles to cross them with; everything a single run needs comes from the run configs and
the profiles, so an experiment file holds only what varies and what is compared. ``extends``
lays a file over another (the comm-loss variant of a matrix is the matrix plus two overrides),
mappings merged key by key, anything else replaced, and a key set to null removed (so a
variant can drop a profile of its parent). ``baseline`` names another experiment whose results
the report puts beside this one's, cell by cell.

Errors name the file and the dotted key, with a suggestion for an unknown key, through the run
config loader's own formatter::

    configs/experiments/x.yaml: robotz: unknown key (did you mean 'robots'?)
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from usar_swarm.base.config.loader import ConfigError, _format_errors, _read_yaml
from usar_swarm.base.config.profiles import profile_path

StartLayout = Literal["bottom_left", "top_right", "middle"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _label(value: Any) -> str:
    """World labels are strings; YAML reads ``20:`` as an int."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return str(value)


class WorldEntry(_Strict):
    """One world size: the run config that builds it and the sim-time budget of its trials."""

    config: Path = Field(description="run config, relative to the experiment file")
    time_limit_s: float = Field(gt=0, description="sim seconds before a trial gives up")


class ProfileRows(_Strict):
    """Which world sizes (rows of the table) run on a profile; all of them when omitted."""

    worlds: list[str] | None = None

    @field_validator("worlds", mode="before")
    @classmethod
    def _labels(cls, value: Any) -> Any:
        return [_label(v) for v in value] if isinstance(value, list) else value


class SeedRule(_Strict):
    """How each trial's ``run.seed`` (and so its world, unless the config fixes ``world.seed``)
    is chosen; see ``usar_swarm.apps.experiment.trials.SEED_RULES``."""

    base: int = 1
    rule: Literal["same_world", "per_start", "per_trial"] = Field(
        "same_world",
        description="same_world: every trial of a world size shares one world, so team sizes "
        "and starts are compared on the same map; per_start: one world per start; "
        "per_trial: a fresh world each trial",
    )


class Reference(_Strict):
    """Published figures to put beside ours: exploration time per world and team size."""

    source: str = ""
    times_s: dict[str, dict[int, float]] = Field(default_factory=dict)
    completion_rate: float | None = Field(None, ge=0, le=1)

    @field_validator("times_s", mode="before")
    @classmethod
    def _labels(cls, value: Any) -> Any:
        return {_label(k): v for k, v in value.items()} if isinstance(value, dict) else value


class ExperimentConfig(_Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    extends: Path | None = Field(None, description="experiment file this one is laid over")
    worlds: dict[str, WorldEntry] = Field(min_length=1)
    robots: list[Annotated[int, Field(ge=1, le=64)]] = Field(min_length=1)
    starts: list[StartLayout] = Field(min_length=1)
    profiles: dict[str, ProfileRows] = Field(
        default_factory=lambda: {"training": ProfileRows()}, min_length=1
    )
    coverage_target: float = Field(0.95, gt=0, le=1)
    variants: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="named sets of dotted run-config overrides crossed with the matrix (radio "
        "models, say), laid over `overrides`; the first is the one the others are compared "
        "with. None: one unnamed variant",
    )
    seed: SeedRule = Field(default_factory=SeedRule)
    overrides: dict[str, Any] = Field(
        default_factory=dict, description="dotted run-config keys, as `usar-swarm run --set`"
    )
    reference: Reference = Field(default_factory=Reference)
    baseline: Path | None = Field(
        None,
        description="experiment file (relative to this one) whose results the report "
        "compares with, cell by cell",
    )
    jobs: int | None = Field(None, ge=1, description="trials at once; default from the cores")
    output: Path | None = Field(
        None,
        description="experiment folder (relative to the working directory, as run.out_dir"
        "); default runs/experiments/<name>",
    )
    source_file: Path | None = Field(None, exclude=True)

    @field_validator("variants")
    @classmethod
    def _variant_names(cls, value: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        for name in value:
            if not name or not all(ch.isalnum() or ch in "_." for ch in name):
                raise ValueError(f"variant name {name!r}: letters, digits, '_' and '.' only")
        return value

    @field_validator("worlds", mode="before")
    @classmethod
    def _world_labels(cls, value: Any) -> Any:
        return {_label(k): v for k, v in value.items()} if isinstance(value, dict) else value

    @property
    def out_dir(self) -> Path:
        return (self.output or Path("runs") / "experiments" / self.name).resolve()

    def default_jobs(self) -> int:
        """Trials at once: one per two cores (a trial is a world plus its agents, and lockstep
        keeps them mostly taking turns), at least one."""
        return self.jobs or max(1, (os.cpu_count() or 1) // 2)

    def rows_of(self, profile: str) -> list[str]:
        rows = self.profiles[profile].worlds
        return list(self.worlds) if rows is None else rows


def _deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if value is None:
            out.pop(key, None)  # null removes the parent's key
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _resolved_data(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The file's mapping with its ``extends`` chain merged in and relative paths made absolute
    (relative to the file that wrote them)."""
    path = path.resolve()
    if path in seen:
        chain = " -> ".join(str(p) for p in (*seen, path))
        raise ConfigError(f"{seen[0]}: extends: circular ({chain})")
    data = _read_yaml(path)
    worlds = data.get("worlds")
    for entry in worlds.values() if isinstance(worlds, dict) else ():
        if isinstance(entry, dict) and isinstance(entry.get("config"), str):
            cfg = Path(entry["config"])
            entry["config"] = str(cfg if cfg.is_absolute() else (path.parent / cfg).resolve())
    base = data.get("baseline")
    if isinstance(base, str) and not Path(base).is_absolute():
        data["baseline"] = str((path.parent / base).resolve())
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: extends: must be a file path (got {parent!r})")
    parent_path = Path(parent) if Path(parent).is_absolute() else path.parent / parent
    if not parent_path.is_file():
        raise ConfigError(f"{path}: extends: file not found: {parent_path}")
    merged = _deep_merge(_resolved_data(parent_path, (*seen, path)), data)
    if "name" not in data:
        raise ConfigError(f"{path}: name: an experiment that extends another needs its own name")
    return merged


def load_experiment(path: Path | str) -> ExperimentConfig:
    """Read, merge (``extends``) and validate an experiment file; check profile and world
    references so that a typo stops the experiment before the first trial."""
    path = Path(path)
    data = _resolved_data(path)
    try:
        exp = ExperimentConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(path, exc, ExperimentConfig)) from exc
    exp.source_file = path.resolve()

    for name, entry in exp.worlds.items():
        if not entry.config.is_file():
            raise ConfigError(f"{path}: worlds.{name}.config: file not found: {entry.config}")
    for profile, rows in exp.profiles.items():
        try:
            profile_path(profile)
        except ConfigError as exc:
            raise ConfigError(f"{path}: profiles.{profile}: {exc}") from exc
        for world in rows.worlds or []:
            if world not in exp.worlds:
                close = difflib.get_close_matches(world, list(exp.worlds), n=1)
                hint = (
                    f" (did you mean '{close[0]}'?)"
                    if close
                    else (f" (worlds: {', '.join(exp.worlds)})")
                )
                raise ConfigError(
                    f"{path}: profiles.{profile}.worlds: unknown world '{world}'{hint}"
                )
    if exp.baseline is not None and not exp.baseline.is_file():
        raise ConfigError(f"{path}: baseline: file not found: {exp.baseline}")
    for world in exp.reference.times_s:
        if world not in exp.worlds:
            close = difflib.get_close_matches(world, list(exp.worlds), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ConfigError(f"{path}: reference.times_s.{world}: unknown world{hint}")
    return exp
