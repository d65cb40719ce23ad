"""Injected communication scenarios: which radio effects are active at a simulated time.

A scenario is a list of :class:`~usar_swarm.base.config.models.ScenarioEvent`, from the run config,
from a scenario YAML file (``events:``) or injected at run time (a run-time event is just one
more event with a start time). :func:`effects_at` folds the events active at ``t`` into one
:class:`Effects`, which the link models apply on top of the physical link budget.

Windows are half-open, ``t_start_s <= t < t_end_s``; an event without ``t_end_s`` never ends.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import Field, ValidationError

from usar_swarm.base.config.loader import ConfigError, _format_errors, _read_yaml
from usar_swarm.base.config.models import ScenarioConfig, ScenarioEvent, Strict, Zone


@dataclass(frozen=True)
class Effects:
    """The injected effects active at one time, independent of robot positions.

    ``partitions`` holds one entry per active partition event: its groups of robot names.
    Robots a partition does not list form one more implicit group ("the rest"), so a partition
    always splits the whole team. ``extra_loss`` is the combined extra loss probability of the
    active loss ramps, ``1 - prod(1 - p_k)``.
    """

    blackout: bool = False
    radio_down: frozenset[str] = frozenset()
    partitions: tuple[tuple[frozenset[str], ...], ...] = ()
    jam_zones: tuple[Zone, ...] = ()
    extra_loss: float = 0.0
    events: tuple[int, ...] = field(default=(), compare=False)

    @property
    def active(self) -> bool:
        return bool(
            self.blackout
            or self.radio_down
            or self.partitions
            or self.jam_zones
            or self.extra_loss > 0.0
        )

    def jammed(self, positions: np.ndarray) -> np.ndarray:
        """(N,) bool: robots whose antenna (x, y) lies inside any active jam zone."""
        points = np.asarray(positions, dtype=float)
        xy = points.reshape(-1, points.shape[-1])[:, :2]
        inside = np.zeros(len(xy), dtype=bool)
        for zone in self.jam_zones:
            inside |= zone_contains(zone, xy)
        return inside

    def blocked(self, names: Sequence[str], positions: np.ndarray) -> np.ndarray:
        """(N,N) bool: directed links i→j that the deterministic effects take down.

        The random extra loss of loss ramps is not in here: the link model draws it, seeded.
        """
        n = len(names)
        blocked = np.zeros((n, n), dtype=bool)
        if self.blackout:
            blocked[:] = True
            return blocked
        # A robot whose radio is down or that sits in a jam zone neither sends nor hears
        silent = np.array([name in self.radio_down for name in names], dtype=bool)
        if self.jam_zones and n:
            silent |= self.jammed(positions)
        blocked[silent, :] = True
        blocked[:, silent] = True
        # Links between different groups of a partition are down
        for groups in self.partitions:
            label = np.full(n, len(groups), dtype=int)  # the implicit "rest" group
            for g, members in enumerate(groups):
                label[[name in members for name in names]] = g
            blocked |= label[:, None] != label[None, :]
        return blocked


def zone_contains(zone: Zone, xy: np.ndarray) -> np.ndarray:
    """(N,) bool: points inside a circle or axis-aligned rectangle (boundary inside)."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    if zone.shape == "circle":
        assert zone.center is not None and zone.radius_m is not None
        d2 = np.sum((xy - np.asarray(zone.center)) ** 2, axis=1)
        return d2 <= zone.radius_m**2
    assert zone.min_xy is not None and zone.max_xy is not None
    lo, hi = np.asarray(zone.min_xy), np.asarray(zone.max_xy)
    return np.all((xy >= lo) & (xy <= hi), axis=1)


def is_active(event: ScenarioEvent, t: float) -> bool:
    """Half-open window: active from ``t_start_s`` up to, not including, ``t_end_s``."""
    return event.t_start_s <= t and (event.t_end_s is None or t < event.t_end_s)


def ramp_loss(event: ScenarioEvent, t: float) -> float:
    """Loss probability of a loss ramp at ``t``: linear from loss_from to loss_to."""
    if event.t_end_s is None or event.t_end_s <= event.t_start_s:
        return event.loss_to
    share = (t - event.t_start_s) / (event.t_end_s - event.t_start_s)
    share = min(max(share, 0.0), 1.0)
    return event.loss_from + (event.loss_to - event.loss_from) * share


def effects_at(events: Iterable[ScenarioEvent], t: float) -> Effects:
    """Fold the events active at ``t`` into one :class:`Effects`."""
    blackout = False
    down: set[str] = set()
    partitions: list[tuple[frozenset[str], ...]] = []
    zones: list[Zone] = []
    keep = 1.0
    active: list[int] = []
    for k, event in enumerate(events):
        if not is_active(event, t):
            continue
        active.append(k)
        if event.kind == "blackout":
            blackout = True
        elif event.kind == "radio_down":
            down.update(event.robots)
        elif event.kind == "partition":
            partitions.append(tuple(frozenset(g) for g in event.groups))
        elif event.kind == "jam":
            assert event.zone is not None
            zones.append(event.zone)
        elif event.kind == "loss_ramp":
            keep *= 1.0 - ramp_loss(event, t)
    return Effects(
        blackout=blackout,
        radio_down=frozenset(down),
        partitions=tuple(partitions),
        jam_zones=tuple(zones),
        extra_loss=1.0 - keep,
        events=tuple(active),
    )


# --------------------------------------------------------------------------- validation


def event_problems(event: ScenarioEvent, *, robots: Sequence[str] | None = None) -> list[tuple]:
    """(key, message) for each way an event cannot be applied; empty when it is fine.

    The config model checks types; this checks what each kind needs (a jam needs a zone, a
    ramp needs an end time) and, given the team, that robot names exist.
    """
    problems: list[tuple[str, str]] = []
    if event.t_end_s is not None and event.t_end_s <= event.t_start_s:
        problems.append(("t_end_s", f"must be after t_start_s ({event.t_start_s})"))
    if event.kind == "radio_down" and not event.robots:
        problems.append(("robots", "a radio_down event needs at least one robot"))
    if event.kind == "partition":
        if len(event.groups) < 1 or not all(event.groups):
            problems.append(("groups", "a partition needs non-empty groups"))
        seen = [name for g in event.groups for name in g]
        if len(seen) != len(set(seen)):
            problems.append(("groups", "a robot is in more than one group"))
    if event.kind == "jam":
        if event.zone is None:
            problems.append(("zone", "a jam event needs a zone"))
        else:
            problems.extend((f"zone.{k}", m) for k, m in zone_problems(event.zone))
    if event.kind == "loss_ramp" and event.t_end_s is None:
        problems.append(("t_end_s", "a loss_ramp needs an end time"))
    if robots is not None:
        known = set(robots)
        for name in list(event.robots) + [n for g in event.groups for n in g]:
            if name not in known:
                problems.append(("robots", f"unknown robot '{name}' (team: {', '.join(robots)})"))
    return problems


def zone_problems(zone: Zone) -> list[tuple[str, str]]:
    if zone.shape == "circle":
        out = []
        if zone.center is None:
            out.append(("center", "a circle needs a center"))
        if zone.radius_m is None or zone.radius_m <= 0:
            out.append(("radius_m", "a circle needs a positive radius_m"))
        return out
    if zone.min_xy is None or zone.max_xy is None:
        return [("min_xy", "a rect needs min_xy and max_xy")]
    if any(lo > hi for lo, hi in zip(zone.min_xy, zone.max_xy, strict=True)):
        return [("max_xy", "must not be below min_xy")]
    return []


def check_events(
    events: Sequence[ScenarioEvent],
    *,
    label: str | Path = "<scenario>",
    prefix: str = "events",
    robots: Sequence[str] | None = None,
) -> None:
    """Raise :class:`ConfigError` naming the file and key of every unusable event."""
    lines = [
        f"{label}: {prefix}.{k}.{key}: {msg}"
        for k, event in enumerate(events)
        for key, msg in event_problems(event, robots=robots)
    ]
    if lines:
        raise ConfigError("\n".join(lines))


class ScenarioFile(Strict):
    """A scenario YAML file: only an ``events:`` list."""

    events: list[ScenarioEvent] = Field(default_factory=list)


def load_scenario(path: Path | str, *, robots: Sequence[str] | None = None) -> list[ScenarioEvent]:
    """Read and check a scenario file; errors name the file and the dotted key."""
    path = Path(path)
    data = _read_yaml(path)
    try:
        parsed = ScenarioFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(path, exc, ScenarioFile)) from exc
    check_events(parsed.events, label=path, robots=robots)
    return parsed.events


def scenario_events(
    config: ScenarioConfig, *, robots: Sequence[str] | None = None
) -> list[ScenarioEvent]:
    """All events of a run: those of ``scenario.file`` first, then the inline ones."""
    events = load_scenario(config.file, robots=robots) if config.file is not None else []
    check_events(config.events, label="<config>", prefix="scenario.events", robots=robots)
    return events + list(config.events)


class Scenario:
    """The events of a run, growing as events are injected at run time."""

    def __init__(
        self, events: Iterable[ScenarioEvent] = (), *, robots: Sequence[str] | None = None
    ) -> None:
        self._robots = list(robots) if robots is not None else None
        self._events: list[ScenarioEvent] = []
        for event in events:
            self.inject(event)

    @property
    def events(self) -> tuple[ScenarioEvent, ...]:
        return tuple(self._events)

    def inject(self, event: ScenarioEvent) -> None:
        """Add an event; raises :class:`ConfigError` when it cannot be applied."""
        check_events([event], label="<injected>", prefix="event", robots=self._robots)
        self._events.append(event)

    def effects_at(self, t: float) -> Effects:
        return effects_at(self._events, t)
