"""Whether two run folders hold the same simulation: every array of ``trajectories.npz`` (the
true poses) and ``commands.npz`` (the commands the world applied) equal to the bit.

For an optimisation that claims to change no behaviour: run the same lockstep config before and
after it and compare the two folders.

    .venv/bin/python bench/compare_runs.py RUN_A RUN_B

Exit 0 when identical; otherwise 1, with each differing array's first differing row and the
largest difference.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

FILES = ("trajectories.npz", "commands.npz")


def differences(a_dir: Path, b_dir: Path) -> list[str]:
    """One line per array that is missing on one side or differs (empty: identical)."""
    out: list[str] = []
    for name in FILES:
        a_path, b_path = a_dir / name, b_dir / name
        if not a_path.is_file() or not b_path.is_file():
            out.append(f"{name}: missing in {a_dir if not a_path.is_file() else b_dir}")
            continue
        with np.load(a_path) as a, np.load(b_path) as b:
            for key in sorted(set(a.files) | set(b.files)):
                if key not in a.files or key not in b.files:
                    out.append(f"{name}[{key}]: only in one run")
                    continue
                x, y = a[key], b[key]
                if x.shape != y.shape:
                    out.append(f"{name}[{key}]: shapes {x.shape} and {y.shape}")
                elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
                    rows = np.nonzero((x != y).reshape(len(x), -1).any(axis=1))[0]
                    diff = np.nanmax(np.abs(x.astype(float) - y.astype(float)))
                    out.append(
                        f"{name}[{key}]: first differs at row {rows[0]}, max |diff| {diff:g}"
                    )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    args = parser.parse_args(argv)
    diffs = differences(args.run_a, args.run_b)
    for line in diffs:
        print(line)
    print("identical" if not diffs else f"{len(diffs)} arrays differ")
    return 0 if not diffs else 1


if __name__ == "__main__":
    sys.exit(main())
