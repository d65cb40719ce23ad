"""Settings of the ``policy`` behaviour: an external policy chooses each robot's goals.

The robot asks for a decision whenever its macro action ends (MADE-Net's convention: it
arrived, a teammate came into view, the goal proved unreachable, or it took too long) and
holds still until the answer arrives; see docs/policy.md for the protocol.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class PolicyConfig(BaseModel):
    """The policy behaviour: an external policy picks each robot's goals (docs/policy.md)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # Observation
    cell_m: float | None = Field(
        1.0,
        gt=0,
        description="cell size of the observation channels (MADE-Net's 3D study: 1 m); "
        "None: the map resolution",
    )
    candidates: int = Field(4, ge=1, le=64, description="K goal candidates per decision")
    victims_channel: bool = Field(
        False,
        description="add a fifth observation channel: the victims the robot's team knows "
        "(off: MADE-Net's four channels)",
    )

    # When a macro action ends
    teammate_radius_m: float = Field(
        3.0, ge=0, description="a teammate whose fresh beacon puts it this close is 'detected'"
    )
    teammate_fresh_s: float = Field(
        2.5, gt=0, description="a beacon older than this (sim s) no longer counts as a detection"
    )
    min_macro_s: float = Field(
        2.0, ge=0, description="a detection does not end a macro action younger than this"
    )
    macro_timeout_s: float = Field(
        30.0,
        gt=0,
        description="a goal still running after this, plus macro_timeout_per_m "
        "per metre of its path cost, ends with 'timeout'",
    )
    macro_timeout_per_m: float = Field(
        3.0, ge=0, description="seconds per metre of path cost added to macro_timeout_s"
    )
    idle_hold_s: float = Field(
        2.0, gt=0, description="a goal naming no valid candidate holds still this long"
    )

    # Waiting for the policy
    decision_timeout_s: float = Field(
        10.0,
        gt=0,
        description="wall seconds (lockstep) or sim seconds (fast, realtime) to wait for a "
        "goal before asking again; in lockstep keep it below run.lockstep_timeout_s",
    )
