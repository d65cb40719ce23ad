"""What an installed (non-editable) package needs: its data files declared."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

tomllib = pytest.importorskip("tomllib")


def test_package_data_globs_ship_every_asset() -> None:
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["usar_swarm"]
    package = REPO / "usar_swarm"
    shipped = {path for pattern in patterns for path in package.glob(pattern) if path.is_file()}
    assets = {
        path
        for path in (package / "assets").rglob("*")
        if path.is_file() and "__pycache__" not in path.parts
    }
    assert assets, "no assets found"
    assert sorted(map(str, assets - shipped)) == []
    # the loaders find the profiles and the robot models where the globs ship them
    from usar_swarm.base.config.loader import builtin_robot_models
    from usar_swarm.base.config.profiles import builtin_profiles

    assert {"full", "training"} <= set(builtin_profiles())
    assert {"husky", "jackal"} <= set(builtin_robot_models())
