"""KISS-ICP's nested config from our flat ``SlamConfig`` (which lives in the shared package)."""

from __future__ import annotations

from kiss_icp.config import KISSConfig
from kiss_icp.config.config import (
    AdaptiveThresholdConfig,
    DataConfig,
    MappingConfig,
    RegistrationConfig,
)

from usar_swarm.base.config.slam import SlamConfig

__all__ = ["to_kiss_config"]


def to_kiss_config(cfg: SlamConfig) -> KISSConfig:
    """KISS-ICP's config with every field set, so no ``KISS_ICP_*`` variable leaks in."""
    return KISSConfig(
        out_dir="results",
        data=DataConfig(max_range=cfg.max_range_m, min_range=cfg.min_range_m, deskew=cfg.deskew),
        registration=RegistrationConfig(
            max_num_iterations=cfg.max_iterations,
            convergence_criterion=cfg.convergence_criterion,
            max_num_threads=cfg.threads,
        ),
        mapping=MappingConfig(
            voxel_size=cfg.voxel_size_m, max_points_per_voxel=cfg.max_points_per_voxel
        ),
        adaptive_threshold=AdaptiveThresholdConfig(
            fixed_threshold=None,
            initial_threshold=cfg.initial_threshold_m,
            min_motion_th=cfg.min_motion_m,
        ),
    )
