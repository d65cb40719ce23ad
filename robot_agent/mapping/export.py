"""map_server files: a trinary PGM plus its YAML, written and read back.

Written as ROS ``map_saver`` does: 254 free, 0 occupied, 205 unknown, the first image row is
the top of the map (largest y), YAML with ``image, resolution, origin [x, y, yaw], negate,
occupied_thresh, free_thresh, mode``. The trinary value of each cell comes from the grid's own
state (its thresholds), not from re-thresholding percentages, so loading gives back exactly
``grid.state()``. Reading follows map_server: ``p = (255 - v) / 255`` (``v / 255`` when
negated), then the mode's thresholds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
import yaml

from robot_agent.mapping.grid import GridGeometry
from robot_agent.mapping.ros import FREE_THRESH, OCCUPIED_THRESH, RosOccupancyGrid
from usar_swarm.base import atomic
from usar_swarm.base.images import read_grey_image

FREE_PIXEL = 254
OCCUPIED_PIXEL = 0
UNKNOWN_PIXEL = 205


class TrinaryMap(Protocol):
    @property
    def geometry(self) -> GridGeometry: ...

    def state(self) -> np.ndarray: ...


def save_map_server(source: TrinaryMap | RosOccupancyGrid, stem: Path) -> tuple[Path, Path]:
    """Write ``stem.pgm`` and ``stem.yaml``; returns both paths.

    ``source`` is an ``OccupancyGrid`` (or anything with ``state()`` and ``geometry``) or a
    ``RosOccupancyGrid`` (its map_server trinary reading is written).
    """
    stem = Path(stem)
    if isinstance(source, RosOccupancyGrid):
        state = source.state()
        origin = source.origin
        resolution = source.resolution
    else:
        state = source.state()
        origin = (*source.geometry.origin, 0.0)
        resolution = source.geometry.resolution
    # Tri-state -> pixels, first row = largest y
    image: np.ndarray = np.full(state.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    image[state == 0] = FREE_PIXEL
    image[state == 1] = OCCUPIED_PIXEL
    image = image[::-1]
    rows, cols = np.shape(image)[:2]
    pgm = stem.with_suffix(".pgm")
    yml = stem.with_suffix(".yaml")
    pgm.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_bytes(pgm, f"P5\n{cols} {rows}\n255\n".encode("ascii") + image.tobytes())
    meta = {
        "image": pgm.name,
        "resolution": float(resolution),
        "origin": [float(origin[0]), float(origin[1]), float(origin[2])],
        "negate": 0,
        "occupied_thresh": OCCUPIED_THRESH,
        "free_thresh": FREE_THRESH,
        "mode": "trinary",
    }
    atomic.write_text(yml, yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
    return pgm, yml


def load_map_server(yaml_path: Path) -> RosOccupancyGrid:
    """Read a map_server YAML and its image -> values (-1, 0..100), origin, resolution.

    Modes: ``trinary`` (0 / 100 / -1), ``scale`` (0, 1..99 between the thresholds, 100)
    and ``raw`` (the pixel value itself), as map_server defines them.
    """
    yaml_path = Path(yaml_path)
    meta = yaml.safe_load(yaml_path.read_text())
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ValueError(f"{yaml_path}: missing key {key!r}")
    mode = meta.get("mode", "trinary")
    occ = float(meta.get("occupied_thresh", OCCUPIED_THRESH))
    free = float(meta.get("free_thresh", FREE_THRESH))
    image = read_grey_image(yaml_path.parent / meta["image"])
    # Pixels -> occupancy probability, image rows back to row = y
    grey = image[::-1].astype(np.float64)
    if mode == "raw":
        values = grey.astype(np.int16)
    else:
        p = grey / 255.0 if int(meta.get("negate", 0)) else (255.0 - grey) / 255.0
        values = np.full(p.shape, -1, dtype=np.int16)
        if mode == "trinary":
            values[p < free] = 0
            values[p > occ] = 100
        elif mode == "scale":
            mid = (p >= free) & (p <= occ)
            values[mid] = np.rint(1.0 + 98.0 * (p[mid] - free) / (occ - free))
            values[p < free] = 0
            values[p > occ] = 100
        else:
            raise ValueError(f"{yaml_path}: unknown mode {mode!r}")
    x, y, yaw = (float(v) for v in meta["origin"])
    rows, cols = values.shape
    return RosOccupancyGrid(
        data=values.astype(np.int8).reshape(-1),
        width=cols,
        height=rows,
        resolution=float(meta["resolution"]),
        origin=(x, y, yaw),
    )
