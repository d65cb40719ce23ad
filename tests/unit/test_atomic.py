"""Atomic result files: the old file or the whole new one, never a part."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from usar_swarm.base.atomic import replacing, write_text


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "summary.json"
    write_text(target, '{"old": true}')
    with pytest.raises(RuntimeError), replacing(target) as tmp:
        tmp.write_text('{"new": tr')  # the process dies mid-write
        raise RuntimeError("killed")
    assert target.read_text() == '{"old": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_writers_that_go_by_the_suffix_write_the_real_file(tmp_path):
    target = tmp_path / "trajectories.npz"
    with replacing(target) as tmp:
        np.savez_compressed(tmp, r1=np.arange(6.0).reshape(2, 3))
    assert np.array_equal(np.load(target)["r1"], np.arange(6.0).reshape(2, 3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trajectories.npz"]


def test_the_file_has_the_permissions_open_would_give_it(tmp_path):
    target = tmp_path / "world.json"
    write_text(target, "{}")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
