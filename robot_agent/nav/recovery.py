"""Stuck detection and recovery behaviours (move_base's ``recovery_behaviors``).

A robot is stuck when it has not moved ``stuck_progress_m`` within ``stuck_time_s`` of sim time
while it should be driving (DWA found nothing safe, wheels spin, or it oscillates in place). The
navigator then runs the next behaviour of the configured sequence; ``max_recoveries`` failed ones
in a row (no real progress in between) make the goal unreachable instead of retrying forever.

Behaviours are a small family with a registry, so a new one (e.g. "wiggle") is one class and one
entry, and the sequence is plain config: ``["clear_and_replan", "rotate", "back_off", ...]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from usar_swarm.base.config.nav import NavConfig
from usar_swarm.base.geometry import wrap_angle


class StuckDetector:
    """Flags no progress: the robot stayed within ``progress_m`` of an anchor for ``window_s``."""

    def __init__(self, *, window_s: float, progress_m: float) -> None:
        self.window_s = window_s
        self.progress_m = progress_m
        self._anchor: np.ndarray | None = None
        self._since = 0.0

    def reset(self, now: float, xy: np.ndarray) -> None:
        self._anchor = np.asarray(xy, dtype=float)[:2].copy()
        self._since = now

    def update(self, now: float, xy: np.ndarray) -> bool:
        """Feed the current position; True once the robot counts as stuck."""
        xy = np.asarray(xy, dtype=float)[:2]
        if self._anchor is None or np.hypot(*(xy - self._anchor)) >= self.progress_m:
            self.reset(now, xy)
            return False
        return now - self._since >= self.window_s


class RecoveryBehaviour(Protocol):
    name: str
    clears_path: bool  # the navigator drops its path and replans from a fresh costmap

    def start(self, now: float, pose: np.ndarray) -> None: ...

    def step(self, now: float, pose: np.ndarray) -> tuple[float, float] | None:
        """(v, w) to command, or None when the behaviour has finished."""
        ...


class RotateRecovery:
    """Turn on the spot by ``angle`` so the lidar sees all around (clears stale obstacles)."""

    name = "rotate"
    clears_path = True

    def __init__(self, cfg: NavConfig) -> None:
        self.angle = cfg.rotate_recovery_rad
        self.speed = cfg.rotate_speed_rps
        self.timeout = cfg.recovery_timeout_s
        self._turned = 0.0
        self._last_yaw = 0.0
        self._t0 = 0.0

    def start(self, now: float, pose: np.ndarray) -> None:
        self._turned, self._last_yaw, self._t0 = 0.0, float(pose[2]), now

    def step(self, now: float, pose: np.ndarray) -> tuple[float, float] | None:
        # Accumulate the turned angle, finish at the target or on timeout
        self._turned += abs(float(wrap_angle(pose[2] - self._last_yaw)))
        self._last_yaw = float(pose[2])
        if self._turned >= self.angle or now - self._t0 >= self.timeout:
            return None
        return 0.0, self.speed


class BackOffRecovery:
    """Reverse straight by ``back_off_m`` (out of a dead end or off an obstacle)."""

    name = "back_off"
    clears_path = True

    def __init__(self, cfg: NavConfig) -> None:
        self.distance = cfg.back_off_m
        self.speed = cfg.back_off_speed_mps
        self.timeout = min(cfg.recovery_timeout_s, 3.0 * cfg.back_off_m / cfg.back_off_speed_mps)
        self._start = np.zeros(2)
        self._t0 = 0.0

    def start(self, now: float, pose: np.ndarray) -> None:
        self._start, self._t0 = np.asarray(pose[:2], dtype=float).copy(), now

    def step(self, now: float, pose: np.ndarray) -> tuple[float, float] | None:
        moved = math.hypot(pose[0] - self._start[0], pose[1] - self._start[1])
        if moved >= self.distance or now - self._t0 >= self.timeout:
            return None
        return -self.speed, 0.0


class ClearAndReplanRecovery:
    """Drop the current path and plan again from the newest map (move_base's clear_costmaps)."""

    name = "clear_and_replan"
    clears_path = True

    def __init__(self, cfg: NavConfig) -> None:
        del cfg

    def start(self, now: float, pose: np.ndarray) -> None:
        del now, pose

    def step(self, now: float, pose: np.ndarray) -> tuple[float, float] | None:
        return None


RECOVERY_BEHAVIOURS: dict[str, Callable[[NavConfig], RecoveryBehaviour]] = {
    "rotate": RotateRecovery,
    "back_off": BackOffRecovery,
    "clear_and_replan": ClearAndReplanRecovery,
}


class RecoveryManager:
    """Hands out the configured behaviours in turn and counts failed recoveries."""

    def __init__(self, cfg: NavConfig) -> None:
        self.cfg = cfg
        self.behaviours = [RECOVERY_BEHAVIOURS[name](cfg) for name in cfg.recovery_sequence]
        self.failures = 0
        self._index = 0
        self._where: np.ndarray | None = None

    def reset(self) -> None:
        self.failures, self._index, self._where = 0, 0, None

    def note_position(self, xy: np.ndarray) -> None:
        """Real progress since the last recovery means it worked: start the count again."""
        if self._where is not None and np.hypot(*(np.asarray(xy)[:2] - self._where)) >= (
            self.cfg.recovery_reset_m
        ):
            self.reset()

    @property
    def exhausted(self) -> bool:
        return self.failures >= self.cfg.max_recoveries

    def next(self, now: float, pose: np.ndarray) -> RecoveryBehaviour | None:
        """Start the next behaviour, or None when ``max_recoveries`` have already failed."""
        if self.exhausted:
            return None
        behaviour = self.behaviours[self._index % len(self.behaviours)]
        self._index += 1
        self.failures += 1
        self._where = np.asarray(pose[:2], dtype=float).copy()
        behaviour.start(now, pose)
        return behaviour
