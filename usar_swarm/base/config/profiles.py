"""Profiles: named partial configs (``usar_swarm/assets/profiles/<name>.yaml``) over a run config.

A profile holds the settings that trade fidelity for speed (lidar pattern and rate, control
tick, publishing rates, SLAM voxels) and nothing about the world or the team, so one run
config serves both a ``full`` and a ``training`` run. Precedence, lowest first: model defaults,
the run config file, the profile, then explicit overrides (``--set``, ``--robots``). The
profile wins over the run config file because a profile that is silently undone by the file it
is applied to would make "the training profile's RTF" mean different things per config.

The merge goes through ``load_config``'s dotted overrides, so validation, error messages and
path resolution are the loader's own; a profile is also validated alone first, so that a typo
in it is reported against the profile's file, not the run config's.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from usar_swarm.base.config.loader import ConfigError, _format_errors, _read_yaml, load_config
from usar_swarm.base.config.models import Config

PROFILE_DIR = Path(__file__).resolve().parents[2] / "assets" / "profiles"


def builtin_profiles() -> list[str]:
    """Names of the profiles shipped in ``usar_swarm/assets/profiles``."""
    if not PROFILE_DIR.is_dir():
        return []
    return sorted(p.stem for p in PROFILE_DIR.glob("*.yaml"))


def profile_path(name: str | Path) -> Path:
    """A profile's file: a YAML path as given, or a built-in profile by name."""
    candidate = Path(name)
    if candidate.suffix in (".yaml", ".yml"):
        if not candidate.is_file():
            raise ConfigError(f"profile {str(name)!r}: file not found")
        return candidate
    path = PROFILE_DIR / f"{name}.yaml"
    if not path.is_file():
        known = builtin_profiles()
        close = difflib.get_close_matches(str(name), known, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else f" (built-in: {', '.join(known)})"
        raise ConfigError(f"unknown profile '{name}'{hint}")
    return path


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping to dotted leaf keys (lists and scalars are leaves)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(flatten(value, f"{dotted}."))
        else:
            out[dotted] = value
    return out


def load_profile(name: str | Path) -> dict[str, Any]:
    """A profile's settings as dotted keys, validated against the config models."""
    path = profile_path(name)
    data = _read_yaml(path)
    try:
        Config.model_validate(data)  # every section has defaults: a partial config validates
    except ValidationError as exc:
        raise ConfigError(_format_errors(path, exc, Config)) from exc
    return flatten(data)


def load_config_with_profile(
    path: Path | str | None = None,
    *,
    profile: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
) -> Config:
    """``load_config`` with a profile laid over the file and under the explicit overrides."""
    merged = load_profile(profile) if profile is not None else {}
    merged.update(overrides or {})
    return load_config(path, overrides=merged)
