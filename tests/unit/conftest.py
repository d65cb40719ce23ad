"""Fixtures shared by the unit tests."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pybullet as p
import pytest
from hypothesis import settings

# Property tests draw the same examples on every run: a failure CI sees, anyone can rerun.
# HYPOTHESIS_PROFILE=explore draws new ones, to look for more.
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def client() -> Iterator[int]:
    """A PyBullet DIRECT client of the test's own, disconnected however the test ends."""
    cid = p.connect(p.DIRECT)
    try:
        yield cid
    finally:
        p.disconnect(physicsClientId=cid)
