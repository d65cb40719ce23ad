"""Fixtures shared by the unit tests."""

from __future__ import annotations

from collections.abc import Iterator

import pybullet as p
import pytest


@pytest.fixture
def client() -> Iterator[int]:
    """A PyBullet DIRECT client of the test's own, disconnected however the test ends."""
    cid = p.connect(p.DIRECT)
    try:
        yield cid
    finally:
        p.disconnect(physicsClientId=cid)
