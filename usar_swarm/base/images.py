"""Grey images as ROS map_server reads them: the floor-plan generator and the map loader's
common reader (no I/O beyond reading the one file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_pgm(path: Path) -> np.ndarray:
    """Binary (P5) or ASCII (P2) PGM with maxval <= 255 -> (rows, cols) uint8."""
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    # Header: magic, width, height, maxval; '#' starts a comment to the end of the line
    while len(tokens) < 4:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while end < len(data) and not data[end : end + 1].isspace():
            end += 1
        tokens.append(data[pos:end])
        pos = end
    magic, width, height, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    if maxval > 255:
        raise ValueError(f"{path}: 16-bit PGM (maxval {maxval}) is not supported")
    if magic == b"P5":
        pixels = np.frombuffer(data, dtype=np.uint8, count=width * height, offset=pos + 1)
    elif magic == b"P2":
        pixels = np.array(data[pos:].split()[: width * height], dtype=np.int64)
    else:
        raise ValueError(f"{path}: not a PGM file (magic {magic!r})")
    image = pixels.reshape(height, width).astype(np.float64)
    if maxval != 255:
        image = np.rint(image * 255.0 / maxval)
    return image.astype(np.uint8)


def read_grey_image(path: Path) -> np.ndarray:
    """A grey image (rows, cols) uint8 as map_server reads it: PGM here, other formats through
    OpenCV, colour channels averaged."""
    if path.suffix.lower() == ".pgm":
        return read_pgm(path)
    import cv2  # other formats map_server reads (PNG, ...), through OpenCV

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{path}: cannot read the image")
    if image.ndim == 3:  # map_server averages the colour channels
        image = np.rint(image[..., :3].mean(axis=2))
    return image.astype(np.uint8)
