"""Settings of the victims to find: where the world puts them, the thermal camera that sees
them, and how the agents keep and share what they found.

The camera's defaults are a FLIR Lepton 3.5 (FLIR Lepton 3.5 datasheet, 500-0771-01 rev. 200):
57 degrees horizontal field of view, 160 x 120 pixels, 8.7 Hz. Its range here is where a
lying person (0.5 m across) still spans about four pixels.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class VictimPlacementShares(_Strict):
    """Relative weights of where a victim lies; normalised, so only their ratios count."""

    rooms: float = Field(
        1.0, ge=0, description="inside a room of a building (the open floor elsewhere)"
    )
    walls: float = Field(1.0, ge=0, description="sitting against a wall")
    rubble: float = Field(1.0, ge=0, description="beside debris or furniture, partly hidden")
    open: float = Field(0.5, ge=0, description="anywhere on the open floor")

    @model_validator(mode="after")
    def _some_weight(self) -> VictimPlacementShares:
        if self.rooms + self.walls + self.rubble + self.open <= 0:
            raise ValueError("at least one placement share must be positive")
        return self


class VictimsConfig(_Strict):
    """Victims in the world: human-sized warm bodies lying on the floor or sitting at walls."""

    count: int = Field(0, ge=0, le=200, description="victims to place; 0: none")
    placement: VictimPlacementShares = Field(default_factory=VictimPlacementShares)
    sitting_share: float = Field(
        0.3, ge=0, le=1, description="share of victims sitting against a wall (the rest lie)"
    )
    min_separation_m: float = Field(
        3.0, ge=0, description="victims lie at least this far apart (centre to centre)"
    )


class ThermalConfig(_Strict):
    """The thermal camera on every robot (defaults: FLIR Lepton 3.5, see the module doc).

    It sits at the robot model's ``camera_link`` (the lidar's link when the model has none),
    tilted down by ``pitch_deg``. The world casts rays from it to points on each victim's
    body; a victim is seen when at least ``min_visible_share`` of its surface that faces the
    camera is in the image, within ``range_m``, not hidden, and spans ``min_pixels``.
    """

    enabled: bool = Field(True, description="detect victims (only when the world has some)")
    hfov_deg: float = Field(57.0, gt=0, lt=180, description="horizontal field of view")
    width: int = Field(160, ge=8, description="image width in pixels")
    height: int = Field(120, ge=8, description="image height in pixels")
    rate_hz: float = Field(8.7, gt=0, description="frames per sim second")
    range_m: float = Field(8.0, gt=0, description="no detection beyond this distance")
    pitch_deg: float = Field(10.0, ge=-45, le=60, description="tilt down from level")
    samples_per_m: float = Field(
        10.0, gt=0, description="surface points per metre along each side of a body's faces"
    )
    min_visible_share: float = Field(
        0.2, gt=0, le=1, description="share of the facing surface that must be seen"
    )
    min_pixels: float = Field(3.0, ge=0, description="the seen part must span this many pixels")
    range_noise_m: float = Field(0.05, ge=0, description="range error std at 0 m")
    range_noise_per_m: float = Field(
        0.02, ge=0, description="range error std added per metre of range"
    )
    bearing_noise_deg: float = Field(0.7, ge=0, description="bearing error std (two pixels)")
    false_positive_rate_hz: float = Field(
        0.02, ge=0, description="spurious detections per sim second of camera time"
    )

    def range_std_m(self, range_m: float) -> float:
        """The std (m) of a detection's range at ``range_m``: it grows with distance."""
        return self.range_noise_m + self.range_noise_per_m * range_m

    def position_std_m(self, range_m: float) -> float:
        """The std (m, root of the two axes' variances) of a detection's position at
        ``range_m``: the range error along the line of sight, the bearing error across it."""
        across = range_m * math.radians(self.bearing_noise_deg)
        return math.hypot(self.range_std_m(range_m), across)


class VictimAgentConfig(_Strict):
    """How an agent keeps its detections and merges its teammates' reports."""

    merge_radius_m: float = Field(
        1.5, gt=0, description="two reports closer than this are one victim (a body is 1.7 m)"
    )
    confirm_hits: int = Field(
        3,
        ge=1,
        description="own detections of one spot, each from its own camera frame, before it "
        "counts as a victim",
    )
    confirm_window_s: float = Field(
        2.0,
        gt=0,
        description="a candidate not detected again within this long is dropped: a victim in "
        "view is seen frame after frame, a spurious detection does not come back",
    )
    gate_sigmas: float = Field(
        3.0,
        gt=0,
        description="a detection joins a candidate within this many standard deviations of "
        "their position errors (the camera's noise at each one's range)",
    )
    gate_slack_m: float = Field(
        0.5,
        ge=0,
        description="added to the candidate gate: the robot's pose error and the seen part of "
        "a body moving as the view changes",
    )
