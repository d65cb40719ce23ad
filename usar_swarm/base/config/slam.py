"""Settings of the lidar odometry: KISS-ICP's own knobs plus our degeneracy fallback.

Defaults are tuned for an indoor VLP-16 (16 rings, 10 Hz) on a ground robot in 20-60 m worlds:
a 50 m range covers the walls of a 60 m world from its middle; 0.5 m voxels give an ATE near
0.2 % of distance in a cluttered 30 m world. 0.3 m voxels cost 2.5x the time for no gain and
0.75 m voxels are faster and as accurate there, but keep fewer points in tight rubble (see
``bench/bench_slam.py``). The wheel-odometry seed is good, hence a 1 m initial threshold
instead of KISS-ICP's 2 m.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class SlamConfig(BaseModel):
    """One flat section; ``to_kiss_config`` maps it onto KISS-ICP's nested config."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # --- KISS-ICP: data
    max_range_m: float = Field(50.0, gt=0, description="points beyond are dropped, map radius")
    min_range_m: float = Field(0.5, ge=0, description="drops hits on the robot's own body")
    deskew: bool = Field(True, description="motion-compensate each sweep (rolling shutter)")
    scan_period_s: float = Field(
        0.1, gt=0, description="time between scans when update() is not told dt (1 / rate)"
    )
    # --- KISS-ICP: mapping
    voxel_size_m: float = Field(0.5, gt=0, description="local map voxel; ICP uses 1.5x this")
    max_points_per_voxel: int = Field(20, ge=1, description="points kept per local-map voxel")
    # --- KISS-ICP: adaptive threshold
    initial_threshold_m: float = Field(
        1.0, gt=0, description="ICP sigma before any deviation sample; wheel seeding is good"
    )
    min_motion_m: float = Field(
        0.1, ge=0, description="prediction deviations below this do not tune the threshold"
    )
    # --- KISS-ICP: registration
    convergence_criterion: float = Field(
        1e-4, gt=0, description="ICP stops when its pose update is smaller than this"
    )
    max_iterations: int = Field(500, ge=1, description="ICP iterations at most per scan")
    threads: int = Field(1, ge=0, description="0 = all cores; one core per agent by default")

    # --- degeneracy and fallback on wheel odometry
    min_points: int = Field(
        100, ge=3, description="fewer ICP points than this after voxelization: fall back"
    )
    fine_source_on_few_points: bool = Field(
        False,
        description="a scan with fewer than min_points at ICP's voxel (1.5 x voxel_size_m) "
        "registers its points at the map's finer voxel (0.5 x voxel_size_m) instead; the "
        "fallback comes only when those are too few as well",
    )
    normal_neighbors: int = Field(10, ge=4, description="k nearest points for a surface normal")
    max_planarity: float = Field(
        0.05, gt=0, lt=1 / 3, description="smallest/total covariance eigenvalue of a plane"
    )
    min_planar_information: float = Field(
        0.05,
        ge=0,
        description="smallest eigenvalue of the mean (x, y, yaw) point-to-plane information",
    )
    degenerate_policy: Literal["hold", "fallback"] = Field(
        "fallback",
        description="a scan that leaves some of (x, y, yaw) free: 'hold' keeps ICP's correction "
        "in the directions it fixes and the wheels' in the free ones (a corridor: along it); "
        "'fallback' takes the wheels' pose for all three",
    )
    max_wheel_disagreement_m: float = Field(
        0.5, gt=0, description="ICP and wheel deltas further apart than this: ICP failed"
    )
    max_wheel_disagreement_rad: float = Field(
        0.3, gt=0, description="the same for the yaw of the two deltas"
    )
    map_on_fallback: bool = Field(
        True, description="insert fallback scans at the wheel pose so the map keeps up"
    )

    # --- gravity: roll and pitch held to the IMU's up direction (no IMU: no correction)
    gravity_gain: float = Field(
        0.3,
        ge=0,
        le=1,
        description="share of the tilt error to gravity removed per scan; 0 turns it off",
    )
    gravity_max_step_rad: float = Field(
        0.02, gt=0, description="largest attitude correction of one scan"
    )
    gravity_max_dynamic_mps2: float = Field(
        0.5,
        ge=0,
        description="skip a scan whose specific force, less the wheels' acceleration, is "
        "further than this from 1 g (bumps, slip: the up direction is not gravity's)",
    )

    @model_validator(mode="after")
    def _range_order(self) -> SlamConfig:
        if self.min_range_m >= self.max_range_m:
            raise ValueError("min_range_m must be below max_range_m")
        return self
