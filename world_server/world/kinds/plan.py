"""``plan``: walls extruded from a floor-plan image (``world.plan``).

The image is a ROS map_server pair (``.yaml`` naming a ``.pgm``/``.png``, as this project's
``maps/<robot>.yaml`` files) or a bare ``.png``/``.pgm`` with ``plan.resolution_m``. Each pixel
is classified as map_server does (``p = (255 - v) / 255``, flipped by ``negate``; free below
``free_thresh``, occupied above ``occupied_thresh``); occupied and unknown pixels are solid.
The world is the image's size, centred on the origin; solid pixels become wall boxes of
``world.wall_height_m`` (runs of a row merged, equal runs of successive rows merged).

Free pixels the robot's footprint cannot reach from the largest open region (sealed rooms,
specks between walls) are made solid too, so the free space is one region; ``info`` says how
much. Each start layout's centre moves to the nearest roomy point of that region.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy import ndimage

from usar_swarm.base.config.models import WorldConfig
from usar_swarm.base.images import read_grey_image
from world_server.world.kinds.base import Built, Site, WorldGenerator, WorldRequestError
from world_server.world.layout import layout_centres
from world_server.world.spec import Part


@dataclass(frozen=True)
class FloorPlan:
    """Solid cells [rows, cols] with row 0 at the smallest y, and metres per cell."""

    solid: np.ndarray
    resolution: float
    source: str
    map_origin: tuple[float, float]  # where the image's bottom-left corner was in its own map

    @property
    def size(self) -> tuple[float, float]:
        rows, cols = self.solid.shape
        return (cols * self.resolution, rows * self.resolution)


def load_floor_plan(cfg: WorldConfig) -> FloorPlan:
    """Read ``cfg.plan.image`` into solid cells; errors name the key."""
    pcfg = cfg.plan
    if pcfg.image is None:
        raise WorldRequestError(key="plan.image", requested=0, achievable=0, detail="not set")
    path = Path(pcfg.image)
    occ, free, negate = pcfg.occupied_thresh, pcfg.free_thresh, 0
    origin = (0.0, 0.0)
    if path.suffix.lower() in (".yaml", ".yml"):
        meta = yaml.safe_load(path.read_text())
        for key in ("image", "resolution"):
            if key not in meta:
                raise ValueError(f"world.plan.image: {path} has no {key!r}")
        resolution = float(meta["resolution"])
        occ = float(meta.get("occupied_thresh", occ))
        free = float(meta.get("free_thresh", free))
        negate = int(meta.get("negate", 0))
        origin = tuple(float(v) for v in meta.get("origin", (0.0, 0.0, 0.0))[:2])  # type: ignore[assignment]
        image = read_grey_image(path.parent / meta["image"])
    else:
        if pcfg.resolution_m is None:
            raise ValueError(
                f"world.plan.resolution_m: a bare image ({path.name}) needs its metres per pixel"
            )
        resolution = float(pcfg.resolution_m)
        image = read_grey_image(path)
    grey = image[::-1].astype(np.float64)  # first image row is the top of the map
    p = grey / 255.0 if negate else (255.0 - grey) / 255.0
    solid = ~(p < free)  # occupied and unknown alike
    del occ  # map_server's occupied threshold only splits solid into walls and unknown
    return FloorPlan(solid=solid, resolution=resolution, source=str(path), map_origin=origin)


def merge_boxes(solid: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover the solid cells with rectangles (row0, row1, col0, col1), ends exclusive.

    Runs of each row are merged with the identical run of the rows above while it lasts; the
    cover is exact (every solid cell in one rectangle, no free cell in any)."""
    rows, _ = solid.shape
    open_runs: dict[tuple[int, int], int] = {}  # (c0, c1) -> first row
    out: list[tuple[int, int, int, int]] = []
    for r in range(rows + 1):
        runs: set[tuple[int, int]] = set()
        if r < rows:
            line = np.concatenate([[False], solid[r], [False]])
            edges = np.flatnonzero(np.diff(line.astype(np.int8)))
            runs = {(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)}
        for run in list(open_runs):
            if run not in runs:
                out.append((open_runs.pop(run), r, run[0], run[1]))
        for run in runs:
            open_runs.setdefault(run, r)
    return sorted(out)


def reachable_cells(solid: np.ndarray, *, resolution: float, robot_radius_m: float) -> np.ndarray:
    """Free cells the robot's footprint sweeps from the largest region its centre can reach."""
    clearance = ndimage.distance_transform_edt(~solid) * resolution
    centre_ok = clearance > robot_radius_m + resolution * math.sqrt(0.5)
    labels, n = ndimage.label(centre_ok, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return np.zeros_like(solid)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    main = labels == int(np.argmax(sizes))
    sweep = ndimage.distance_transform_edt(~main) * resolution <= robot_radius_m + 2 * resolution
    return sweep & ~solid


class PlanGenerator(WorldGenerator):
    kind = "plan"

    def size(self, cfg: WorldConfig) -> tuple[float, float]:
        return load_floor_plan(cfg).size

    def build(self, site: Site) -> Built:
        plan = load_floor_plan(site.cfg)
        res = plan.resolution
        spec = site.spec

        # Keep the free space the robot can reach; the rest is solid
        keep = reachable_cells(plan.solid, resolution=res, robot_radius_m=site.robot_radius_m)
        if not keep.any():
            raise WorldRequestError(
                key="plan.image",
                requested=float((~plan.solid).sum() * res * res),
                achievable=0.0,
                detail=f"{plan.source}: no free area the robot fits in (m^2 free vs reachable)",
            )
        sealed = ~plan.solid & ~keep
        solid = ~keep

        # Solid cells as wall boxes
        w, h = spec.size
        hz = spec.wall_height_m / 2
        boxes = merge_boxes(solid)
        for r0, r1, c0, c1 in boxes:
            x = -w / 2 + 0.5 * (c0 + c1) * res
            y = -h / 2 + 0.5 * (r0 + r1) * res
            spec.walls.append(Part.box(0.5 * (c1 - c0) * res, 0.5 * (r1 - r0) * res, hz, x=x, y=y))

        # Start centres: the nearest roomy reachable point to each default centre
        clearance = ndimage.distance_transform_edt(keep) * res
        roomy = clearance >= min(site.start_clear_radius_m, 0.8 * float(clearance.max()))
        rr, cc = np.nonzero(roomy)
        xs = -w / 2 + (cc + 0.5) * res
        ys = -h / 2 + (rr + 0.5) * res
        centres = {}
        for name, (cx, cy) in layout_centres(spec.size).items():
            k = int(np.argmin(np.hypot(xs - cx, ys - cy)))
            centres[name] = (float(xs[k]), float(ys[k]))

        free_m2 = float(keep.sum()) * res * res
        report = {
            "source": plan.source,
            "resolution_m": res,
            "map_origin": list(plan.map_origin),
            "wall_boxes": len(boxes),
            "free_m2": free_m2,
            "sealed_free_m2": float(sealed.sum()) * res * res,
            "solid_share": float(solid.mean()),
        }
        return Built(placed=[], report=report, centres=centres)
