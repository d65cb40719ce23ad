"""What an installed (non-editable) package needs: its data files declared, and the parts of
the policy interface that need no RL library importable without one."""

from __future__ import annotations

import subprocess
import sys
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


# Runs in a fresh interpreter where importing pettingzoo or gymnasium fails, as without the extra
WITHOUT_RL = """
import sys
sys.modules["pettingzoo"] = None
sys.modules["gymnasium"] = None
from usar_swarm.apps.policy import PolicyClient, RewardWeights, macro_reward, to_observation
import usar_swarm.apps.policy.client
import usar_swarm.apps.cli
try:
    from usar_swarm.apps.policy import UsarParallelEnv
except ImportError as exc:
    print(exc)
else:
    raise SystemExit("the env imported without pettingzoo")
"""


def test_the_policy_client_imports_without_the_rl_extra() -> None:
    res = subprocess.run(
        [sys.executable, "-c", WITHOUT_RL], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert "pip install 'usar-swarm[rl]'" in res.stdout
    assert res.stdout.startswith("usar_swarm.apps.policy.env: the PettingZoo env")
