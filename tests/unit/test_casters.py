"""The embree caster's scene APIs: Embree's C API called from numba (``direct``) against the
``embreex`` binding on the same scenes, and the fallback when the direct path cannot load.

(The agreement of the embree caster with PyBullet's ``rayTestBatch`` is in test_lidar.py.)
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from usar_swarm.base.config.models import LidarConfig
from usar_swarm.base.geometry import pose_matrix
from world_server.sensors.casters import SCENE_APIS, make_caster, rtcore
from world_server.sensors.casters.scenes import make_scenes
from world_server.sensors.lidar import BeamPattern

from .test_lidar import build_clutter, place_robot

FLOAT_NOISE_M = 1e-4  # float32 distances of up to 30 m, robust and non-robust edge tests


def lidar_and_scattered_casts(cid: int, r1: int, r2: int, casters: list) -> list[np.ndarray]:
    """Each caster's distances for lidar sweeps from r1 (blind to itself, r2 in view) at three
    poses, one step's fans of both robots, and scattered rays: the same rays for every one."""
    dirs_s = BeamPattern.from_config(LidarConfig()).directions.reshape(-1, 3)
    out: list[list[np.ndarray]] = [[] for _ in casters]
    poses = [((0.0, 0.0, 0.3), (1.4, 0.9, 0.6)), ((5.0, -3.0, -1.0), (4.0, -4.5, 1.1)),
             ((-6.0, -5.0, 0.8), (-4.8, -4.4, 2.0))]  # fmt: skip
    for (x, y, yaw), (x2, y2, yaw2) in poses:
        place_robot(cid, r1, x, y, yaw, joints=x)
        place_robot(cid, r2, x2, y2, yaw2, joints=y2)
        dirs = dirs_s @ pose_matrix(0, 0, 0, 0.05, -0.03, yaw)[:3, :3].T
        origin = np.array([x, y, 0.7])
        fan_o = np.array([origin, (x2, y2, 0.75)])
        fan_d = np.concatenate([dirs[:1440], dirs[1440:2880]])
        for k, caster in enumerate(casters):
            caster.update_dynamic()
            out[k].append(caster.cast(np.broadcast_to(origin, dirs.shape), dirs, 30.0,
                                      exclude_robot=r1))  # fmt: skip
            out[k].append(caster.cast_fans(fan_o, fan_d, [1440, 1440], 30.0,
                                           exclude_robots=[r1, r2]))  # fmt: skip
    rng = np.random.default_rng(5)
    origins = np.column_stack(
        [rng.uniform(-8, 8, 20000), rng.uniform(-6, 6, 20000), rng.uniform(0.2, 3.0, 20000)]
    )
    dirs = rng.normal(size=(20000, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    for k, caster in enumerate(casters):
        out[k].append(caster.cast(origins, dirs, 30.0))
    return [np.concatenate(o) for o in out]


def differ(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rays whose distances differ beyond float noise (a hit against none counts)."""
    with np.errstate(invalid="ignore"):  # inf - inf
        close = np.abs(a - b) <= FLOAT_NOISE_M
    return ~((np.isinf(a) & np.isinf(b)) | close)


def test_the_direct_path_loads_on_embreexs_library() -> None:
    core = rtcore.load()  # checks the RTCRayHit layout on the library itself
    assert core.version // 10000 == 4
    assert core.path in rtcore.library_candidates()
    assert "embreex" in str(core.path)
    assert core.intersect1 != 0


def test_direct_and_embreex_give_the_same_distances_on_the_same_scene(client: int) -> None:
    hf, r1, r2 = build_clutter(client)
    opts = {"robots": [r1, r2], "heightfields": [hf], "robust": True, "build_quality": "medium"}
    direct = make_caster("embree", client, api="direct", **opts)
    embreex = make_caster("embree", client, api="embreex", **opts)
    assert (direct.api, embreex.api) == ("direct", "embreex")
    d, e = lidar_and_scattered_casts(client, r1, r2, [direct, embreex])
    hits = np.isfinite(e)
    assert 0.3 < hits.mean() < 0.95  # a real mix of hits and misses
    assert not differ(d, e).any()
    assert np.abs(d[hits] - e[hits]).max() <= 1e-5  # the same BVH and tests: float noise only


def test_threads_split_a_cast_without_changing_a_distance(client: int) -> None:
    hf, r1, r2 = build_clutter(client)
    one = make_caster("embree", client, robots=[r1, r2], heightfields=[hf])
    three = make_caster("embree", client, robots=[r1, r2], heightfields=[hf], num_threads=3)
    assert three._scene_api.threads == 3
    a, b = lidar_and_scattered_casts(client, r1, r2, [one, three])
    assert np.isfinite(a).mean() > 0.3
    assert np.array_equal(a, b)  # bit for bit: each ray is cast once, by one thread


def test_default_fast_scenes_agree_with_embreexs_robust_ones(client: int) -> None:
    """The defaults (non-robust edge tests, a high-quality BVH) against ``embreex``'s robust
    medium scenes: seams may let an odd ray through, not more."""
    hf, r1, r2 = build_clutter(client)
    fast = make_caster("embree", client, robots=[r1, r2], heightfields=[hf])
    robust = make_caster("embree", client, robots=[r1, r2], heightfields=[hf], api="embreex",
                         robust=True)  # fmt: skip
    assert fast.api == "direct"
    f, r = lidar_and_scattered_casts(client, r1, r2, [fast, robust])
    bad = differ(f, r)
    print(f"fast vs robust scenes: {bad.sum()} of {bad.size} rays differ beyond float noise")
    assert bad.mean() <= 1e-4


def test_direct_falls_back_to_embreex_with_the_reason_logged(
    client: int, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def unavailable() -> rtcore.RTCore:
        raise rtcore.RTCoreUnavailable("no libembree4 here (test)")

    monkeypatch.setattr(rtcore, "load", unavailable)
    hf, r1, r2 = build_clutter(client)
    with caplog.at_level(logging.WARNING):
        caster = make_caster("embree", client, robots=[r1, r2], heightfields=[hf])
    assert caster.api == "embreex"
    assert "no libembree4 here (test)" in caplog.text
    dirs = BeamPattern.from_config(LidarConfig()).directions.reshape(-1, 3)
    assert np.isfinite(caster.cast(np.zeros_like(dirs) + (0, 0, 0.7), dirs, 30.0)).mean() > 0.3


def test_load_says_why_it_cannot(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rtcore, "library_candidates", lambda: [])
    with pytest.raises(rtcore.RTCoreUnavailable, match="no libembree4 found beside embreex"):
        rtcore.load.__wrapped__()
    with pytest.raises(rtcore.RTCoreUnavailable, match="cannot load /nonexistent/libembree4.so"):
        rtcore.RTCore(Path("/nonexistent/libembree4.so"))


def test_unknown_scene_api_and_quality_are_errors() -> None:
    assert set(SCENE_APIS) == {"direct", "embreex"}
    with pytest.raises(ValueError, match="unknown embree scene API 'optix'; known:"):
        make_scenes("optix")
    with pytest.raises(ValueError, match="build quality 'best' not in"):
        make_scenes("direct", quality="best")


def test_rigid_links_fold_wheels_and_mounts_but_not_what_moves() -> None:
    """A wheel spinning on its axle and a fixed mount move with the base as one piece (one
    scene for the embree caster); a spinning box, an off-axle cylinder and what hangs from
    them do not."""
    import pybullet as p

    from usar_swarm.base.config.loader import ROBOT_MODELS, load_robot_model
    from world_server.robot import Robot
    from world_server.sensors.casters.bullet_scene import rigid_links

    cid = p.connect(p.DIRECT)
    try:
        axle = p.getQuaternionFromEuler((np.pi / 2, 0.0, 0.0))  # cylinder z along the y axle

        def cylinder(at=(0.0, 0.0, 0.0), turn=axle):
            return p.createCollisionShape(
                p.GEOM_CYLINDER, radius=0.1, height=0.05, collisionFramePosition=at,
                collisionFrameOrientation=turn, physicsClientId=cid,
            )  # fmt: skip

        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.05] * 3, physicsClientId=cid)
        links = [  # (shape, parent link + 1 (0 = the base), joint, COM offset)
            (cylinder(), 0, p.JOINT_REVOLUTE, (0.0, 0.0, 0.0)),  # 0: a wheel
            (box, 0, p.JOINT_REVOLUTE, (0.0, 0.0, 0.0)),  # 1: a box turning
            (cylinder((0.03, 0.0, 0.0)), 0, p.JOINT_REVOLUTE, (0.0, 0.0, 0.0)),  # 2: off its axle
            (box, 0, p.JOINT_FIXED, (0.0, 0.0, 0.0)),  # 3: a sensor mount
            (cylinder(), 2, p.JOINT_FIXED, (0.0, 0.0, 0.0)),  # 4: fixed to the turning box
            (cylinder(turn=(0, 0, 0, 1)), 0, p.JOINT_REVOLUTE, (0.0, 0.0, 0.0)),  # 5: across
            (cylinder(), 0, p.JOINT_REVOLUTE, (0.02, 0.0, 0.01)),  # 6: a wheel, COM off-centre
        ]
        body = p.createMultiBody(
            baseMass=1.0,
            baseCollisionShapeIndex=box,
            linkMasses=[0.1] * len(links),
            linkCollisionShapeIndices=[s for s, *_ in links],
            linkVisualShapeIndices=[-1] * len(links),
            linkPositions=[(0.2 * k, 0.3, 0.0) for k in range(len(links))],
            linkOrientations=[(0, 0, 0, 1)] * len(links),
            linkInertialFramePositions=[com for *_, com in links],
            linkInertialFrameOrientations=[(0, 0, 0, 1)] * len(links),
            linkParentIndices=[parent for _, parent, *_ in links],
            linkJointTypes=[joint for _, _, joint, _ in links],
            linkJointAxis=[(0, 1, 0)] * len(links),
            physicsClientId=cid,
        )
        # PyBullet may renumber the links (parents first): compare by what each link is
        names = [p.getJointInfo(body, j, physicsClientId=cid)[12].decode() for j in range(7)]
        found = {names[j] for j in rigid_links(cid, body)}
        assert found == {"link1", "link4", "link7"}  # named in creation order, from 1
        # A Jackal from its URDF: four wheels (32-gon hulls, 0.5 mm) and the fixed mounts
        jackal = Robot.spawn(
            cid, load_robot_model("jackal", base=ROBOT_MODELS), name="r1", x=3.0, y=0.0, yaw=0.0
        )
        joints = p.getNumJoints(jackal.body_id, physicsClientId=cid)
        assert rigid_links(cid, jackal.body_id) == list(range(joints))
        assert rigid_links(cid, jackal.body_id, tolerance=1e-4) == [
            j for j in range(joints) if j not in jackal.left_joints + jackal.right_joints
        ]
        caster = make_caster("embree", cid, robots=[jackal])
        links_of = dict(zip(caster._bodies, caster._body_links, strict=True))
        assert links_of[jackal.body_id] == [-1]  # one scene for the whole robot
        assert len(links_of[body]) == 1 + 4  # the base and the four links that move
    finally:
        p.disconnect(cid)
