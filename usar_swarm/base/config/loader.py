"""Load a run config from YAML: validate, resolve references, report errors by file and key.

An error names the file, the dotted key path and, for an unknown key, the nearest valid key::

    configs/demo.yaml: robots.cuont: unknown key (did you mean 'count'?)
"""

from __future__ import annotations

import difflib
import types
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from usar_swarm.base.config.models import Config, RobotModelConfig

ASSETS = Path(__file__).resolve().parents[2] / "assets"
ROBOT_MODELS = ASSETS / "robots"


class ConfigError(ValueError):
    """A config file that cannot be used; the message names file and key."""


def builtin_robot_models() -> list[str]:
    return sorted(p.name for p in ROBOT_MODELS.iterdir() if (p / f"{p.name}.yaml").is_file())


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of sections")
    return data


def _model_at(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The pydantic model class that owns the last key of ``loc``."""
    current: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return None
        field = current.model_fields.get(part)
        if field is None:
            return None
        current = _inner_model(field.annotation)
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _inner_model(annotation: Any) -> Any:
    """Strip Optional/list/dict/Union wrappers down to a BaseModel, if one is inside."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType, list, tuple, dict):
        for arg in typing.get_args(annotation):
            inner = _inner_model(arg)
            if inner is not None:
                return inner
    return None


def _format_errors(path: Path | str, exc: ValidationError, root: type[BaseModel]) -> str:
    lines = []
    for err in exc.errors():
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and "[" in p))
        key = ".".join(str(p) for p in loc) or "<top>"
        if err["type"] == "extra_forbidden":
            owner = _model_at(root, loc)
            valid = list(owner.model_fields) if owner else []
            close = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.5)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            if not close and valid:
                hint = f" (valid keys: {', '.join(valid)})"
            lines.append(f"{path}: {key}: unknown key{hint}")
        else:
            msg = err["msg"]
            if err["type"] == "literal_error":
                msg = msg.replace("Input should be", "must be")
            lines.append(f"{path}: {key}: {msg} (got {err.get('input')!r})")
    return "\n".join(lines)


def load_robot_model(ref: str | dict[str, Any], *, base: Path) -> RobotModelConfig:
    """Resolve a robot model reference: built-in name, YAML path, or inline mapping."""
    if isinstance(ref, dict):
        source, data = base, dict(ref)
    else:
        candidate = (base / ref) if not Path(ref).is_absolute() else Path(ref)
        if ref in builtin_robot_models():
            source = ROBOT_MODELS / ref / f"{ref}.yaml"
        elif candidate.suffix in (".yaml", ".yml") and candidate.is_file():
            source = candidate
        else:
            known = builtin_robot_models()
            close = difflib.get_close_matches(ref, known, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (built-in: {', '.join(known)})"
            raise ConfigError(f"robots.model: unknown robot model '{ref}'{hint}")
        data = _read_yaml(source)
        source = source.parent
    try:
        model = RobotModelConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(source, exc, RobotModelConfig)) from exc
    if not model.urdf.startswith("pybullet_data:"):
        urdf = Path(model.urdf)
        urdf = urdf if urdf.is_absolute() else (source / urdf).resolve()
        if not urdf.is_file():
            raise ConfigError(f"{source}: urdf: file not found: {urdf}")
        model.urdf = str(urdf)
    return model


def _set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    node = data
    parts = dotted.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted}: '{part}' is not a section")
    node[parts[-1]] = value


def load_config(
    path: Path | str | None = None,
    *,
    overrides: dict[str, Any] | None = None,
) -> Config:
    """Read, override and validate a run config; resolve relative paths and the robot model.

    ``overrides`` maps dotted keys (``robots.count``) to values, as the CLI flags do.
    """
    path = Path(path) if path is not None else None
    data = _read_yaml(path) if path is not None else {}
    base = path.resolve().parent if path is not None else Path.cwd()
    for dotted, value in (overrides or {}).items():
        _set_dotted(data, dotted, value)
    label = path if path is not None else "<defaults>"

    robots = data.get("robots")
    model_ref = robots.get("model", "jackal") if isinstance(robots, dict) else "jackal"
    if isinstance(model_ref, (str, dict)):
        try:
            resolved = load_robot_model(model_ref, base=base)
        except ConfigError as exc:
            raise ConfigError(f"{label}: {exc}") from exc
        data.setdefault("robots", {})
        if isinstance(data["robots"], dict):
            data["robots"]["model"] = resolved.model_dump()

    try:
        config = Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(label, exc, Config)) from exc

    # Relative paths in a config are relative to that config file.
    if config.world.file is not None:
        world_file = config.world.file
        world_file = world_file if world_file.is_absolute() else (base / world_file).resolve()
        if not world_file.is_file():
            raise ConfigError(f"{label}: world.file: no such file {world_file}")
        config.world.file = world_file
    image = config.world.plan.image
    if image is not None:
        image = image if image.is_absolute() else (base / image).resolve()
        if not image.is_file():
            raise ConfigError(f"{label}: world.plan.image: no such file {image}")
        config.world.plan.image = image
    if config.scenario.file is not None:
        _load_scenario_into(config, base)
    prior = config.agent.mapping.prior_map
    if prior is not None:
        prior = prior if prior.is_absolute() else (base / prior).resolve()
        if not prior.is_file():
            raise ConfigError(f"{label}: agent.mapping.prior_map: no map_server YAML at {prior}")
        config.agent.mapping.prior_map = prior
    if config.agent.waypoints_file is not None:
        _load_waypoints_into(config, base, label)
    return config


def _load_scenario_into(config: Config, base: Path) -> None:
    """Read the scenario file's events into ``scenario.events`` (before the inline ones), so
    the effective config holds the events and a copied run folder replays without the file."""
    from usar_swarm.base.comm.scenario import load_scenario

    path = config.scenario.file
    assert path is not None
    path = path if path.is_absolute() else (base / path).resolve()
    events = load_scenario(path, robots=config.robots.robot_names())
    config.scenario.events = [*events, *config.scenario.events]
    config.scenario.file = None


def _load_waypoints_into(config: Config, base: Path, label: Path | str) -> None:
    """Read the waypoint file into ``agent.waypoints`` so agents on any host receive them;
    the effective config keeps the routes, not the file's path."""
    from usar_swarm.base.waypoints import WaypointError, load_waypoints

    path = config.agent.waypoints_file
    assert path is not None
    path = path if path.is_absolute() else (base / path).resolve()
    config.agent.waypoints_file = path
    try:
        routes = load_waypoints(path)
    except WaypointError as exc:
        raise ConfigError(f"{label}: agent.waypoints_file: {exc}") from exc
    names = config.robots.robot_names()
    unknown = sorted(set(routes) - set(names))
    if unknown:
        close = difflib.get_close_matches(unknown[0], names, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else f" (robots: {', '.join(names)})"
        raise ConfigError(f"{path}: robot '{unknown[0]}' is not in the team{hint}")
    config.agent.waypoints = {
        r: [(w.x, w.y, w.yaw, w.hold_s) for w in wps] for r, wps in routes.items()
    }
    config.agent.waypoints_file = None


def robot_model(config: Config) -> RobotModelConfig:
    """The resolved robot model of a loaded config."""
    model = config.robots.model
    if isinstance(model, RobotModelConfig):
        return model
    return load_robot_model(model, base=Path.cwd())


def dump_config(config: Config) -> str:
    """The effective config as YAML, as saved in every run folder."""
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)


def config_from_yaml_text(text: str, *, label: str = "<effective>") -> Config:
    """Rebuild a config from its effective YAML (as agents receive it from the world)."""
    data = yaml.safe_load(text) or {}
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(label, exc, Config)) from exc
