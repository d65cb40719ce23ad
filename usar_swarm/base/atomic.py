"""Result files written atomically: a reader (or a run killed mid-write) sees the old file or
the whole new one, never a truncated file under the final name.

Each writer writes a temporary file beside the target and renames it over the target
(``os.replace`` is atomic on one file system)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def replacing(path: Path | str, *, mode: int | None = None) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix, so writers that go by it keep working)
    that replaces ``path`` when the block ends; removed instead when the block raises.
    ``mode``: the file's permissions (default: as open() would have made it)."""
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask() if mode is None else mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text(path: Path | str, text: str, *, mode: int | None = None) -> None:
    with replacing(path, mode=mode) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes(path: Path | str, data: bytes) -> None:
    with replacing(path) as tmp:
        tmp.write_bytes(data)
