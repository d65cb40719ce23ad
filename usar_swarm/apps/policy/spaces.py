"""Gymnasium spaces of the policy interface and the conversion of a request into them.

Only :func:`observation_space` needs Gymnasium (the ``rl`` extra); the conversion and the
lattice are plain numpy, so a client without the extra can use them."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from usar_swarm.base.messages import PolicyObs

if TYPE_CHECKING:
    from gymnasium import spaces

RL_EXTRA_HINT = (
    "the PettingZoo env and its Gymnasium spaces need PettingZoo and Gymnasium: "
    "pip install 'usar-swarm[rl]'"
)

TEAMMATE_FIELDS = (
    "known", "x", "y", "yaw", "age_s", "detected", "goal_known", "goal_x", "goal_y",
    "prev_known", "prev_x", "prev_y", "aligned",
)  # fmt: skip


def lattice_shape(size_m: tuple[float, float], cell_m: float) -> tuple[int, int]:
    """(rows, cols) of the observation lattice over a W x H world (robot_agent.policy_obs)."""
    w, h = size_m
    return max(1, math.ceil(h / cell_m - 1e-9)), max(1, math.ceil(w / cell_m - 1e-9))


def observation_space(
    *, shape: tuple[int, int], k: int, teammates: int, channels: int = 4
) -> spaces.Dict:
    """The observation of one robot; ``channels`` 5 adds the known victims' map channel."""
    try:
        from gymnasium import spaces
    except ImportError as exc:
        raise ImportError(f"observation_space: {RL_EXTRA_HINT} ({exc})") from exc
    inf = np.inf
    return spaces.Dict({
        "map": spaces.Box(0.0, 1.0, (channels, *shape), np.float32),
        "pose": spaces.Box(-inf, inf, (3,), np.float32),
        "teammate_detected": spaces.Discrete(2),
        "teammates": spaces.Box(-inf, inf, (teammates, len(TEAMMATE_FIELDS)), np.float32),
        "candidates": spaces.Box(-inf, inf, (k, 4), np.float32),
        "action_mask": spaces.MultiBinary(k),
        "explored_m2": spaces.Box(0.0, inf, (1,), np.float32),
        "time_s": spaces.Box(0.0, inf, (1,), np.float32),
    })  # fmt: skip


def to_observation(msg: PolicyObs, *, k: int) -> dict[str, np.ndarray | int]:
    """A request as a sample of :func:`observation_space` (channels scaled to 0..1)."""
    mates = np.zeros((len(msg.teammates), len(TEAMMATE_FIELDS)), np.float32)
    for i, m in enumerate(msg.teammates):
        if m.get("known"):
            mates[i, 0:6] = [1.0, *m["pose"][:3], m["age_s"], float(m["detected"])]
        if m.get("goal") is not None:
            mates[i, 6:9] = [1.0, *m["goal"][:2]]
        if m.get("prev_goal") is not None:
            mates[i, 9:12] = [1.0, *m["prev_goal"][:2]]
        mates[i, 12] = float(bool(m.get("aligned")))  # its frame is known, heard lately or not
    mask = np.zeros(k, np.int8)
    mask[: min(k, msg.n_candidates)] = 1
    return {
        "map": np.asarray(msg.channels, np.float32) / 255.0,
        "pose": np.asarray(msg.pose, np.float32),
        "teammate_detected": int(msg.teammate_detected),
        "teammates": mates,
        "candidates": np.asarray(msg.candidates, np.float32).reshape(k, 4),
        "action_mask": mask,
        "explored_m2": np.array([msg.explored_m2], np.float32),
        "time_s": np.array([msg.stamp], np.float32),
    }
