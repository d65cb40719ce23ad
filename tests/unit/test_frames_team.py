"""Three robots without a shared frame: alignment through a teammate, the merged map in one's
own frame, and the world's re-expression and scoring of what they report."""

from __future__ import annotations

import math

import numpy as np

from robot_agent.frames.aligner import FrameAligner, fuse_aligned, pose_in
from robot_agent.frames.registration import Submap
from tests.unit.frames_scenes import building
from usar_swarm.base import se2
from usar_swarm.base.config import Config
from usar_swarm.base.messages import FrameReport, LocalMap, pack_layer, unpack_layer
from world_server import frames as world_frames

POSES = {  # true start of each robot's frame in the world
    "r1": se2.se2(-9.0, -5.0, math.radians(12.0)),
    "r2": se2.se2(0.5, 3.0, math.radians(-140.0)),
    "r3": se2.se2(9.0, -4.0, math.radians(75.0)),
}
WINDOWS = {  # what each robot has seen: r1 and r3 barely overlap, r2 overlaps both
    "r1": (-12.5, -8.5, -1.0, 8.5),
    "r2": (-5.0, -8.5, 5.0, 8.5),
    "r3": (1.0, -8.5, 12.5, 8.5),
}


def maps() -> dict[str, Submap]:
    scene = building(seed=11)
    return {n: scene.observe(POSES[n], WINDOWS[n]) for n in POSES}


def truth(a: str, b: str) -> np.ndarray:
    return se2.inverse(POSES[a]) @ POSES[b]


def report_of(aligner: FrameAligner, now: float) -> list[tuple[str, str, np.ndarray, float]]:
    return [(a, b, t, c) for a, b, t, c, _ in aligner.own_edges()]


def test_a_robot_aligns_a_teammate_it_never_overlapped_through_a_third() -> None:
    m = maps()
    r1, r2 = FrameAligner("r1"), FrameAligner("r2")
    # r1 and r3 overlap too little to register directly
    assert r1.try_align(1.0, m["r1"], "r3", m["r3"]).outcome == "refused"
    assert r1.transform("r3") is None
    # r1 meets r2, r2 meets r3; r2 tells r1 what it accepted
    assert r1.try_align(2.0, m["r1"], "r2", m["r2"]).outcome == "new"
    assert r2.try_align(3.0, m["r2"], "r3", m["r3"]).outcome == "new"
    r1.take_reported("r2", report_of(r2, 3.0), 3.0)
    assert r1.aligned() == {"r2", "r3"}
    for peer in ("r2", "r3"):
        t = r1.transform(peer)
        assert t is not None
        dt, dr = se2.difference(t, truth("r1", peer))
        assert dt < 0.2 and math.degrees(dr) < 2.0, (peer, dt, math.degrees(dr))
    # r2 takes r1's estimate of their two frames (a rendezvous is symmetric) ...
    r2.take_reported("r1", report_of(r1, 4.0), 4.0)
    t21 = r2.transform("r1")
    assert t21 is not None and se2.difference(t21, truth("r2", "r1"))[0] < 0.2
    # ... but hearsay never overwrites what a robot estimated itself
    held = r1.transform("r2")
    r1.take_reported("r3", [("r1", "r2", se2.se2(9.0, 9.0, 1.0), 0.99)], 5.0)
    assert np.array_equal(r1.transform("r2"), held)
    assert (
        r1.counts["attempts"] == 2
        and r1.counts["refused_overlap_share_too_small"]
        + r1.counts["refused_overlap_too_small"]
        + r1.counts["refused_ambiguous"]
        + r1.counts["refused_occupied_cells_disagree"]
        == 1
    )


def test_a_teammate_is_tried_again_only_once_a_map_has_grown() -> None:
    m = maps()
    r1 = FrameAligner("r1")
    known = int((m["r3"].state >= 0).sum())
    assert r1.due(0.0, "r3", known, 0.1)
    r1.try_align(0.0, m["r1"], "r3", m["r3"])
    assert not r1.due(10.0, "r3", known, 0.1)  # same map: no retry
    assert r1.due(10.0, "r3", 2 * known, 0.1)
    own = int((m["r1"].state >= 0).sum())
    assert r1.due(10.0, "r3", known, 0.1, 2 * own)  # own map grew: worth another try
    assert not r1.due(1.0, "r3", 2 * known, 0.1)  # too soon
    assert not r1.due(10.0, "r4", 10, 0.1)  # too little known


def test_the_team_map_in_own_frame_places_a_teammate_s_walls_on_the_truth() -> None:
    scene = building(seed=11)
    window = (-12.5, -8.5, 12.5, 8.5)
    t_w_a, t_w_b = POSES["r1"], POSES["r2"]
    full_in_a = scene.observe(t_w_a, window)
    b = scene.observe(t_w_b, (0.0, -8.5, 12.5, 8.5))
    own = scene.observe(t_w_a, (-12.5, -8.5, 0.0, 8.5))
    q = {
        n: np.where(s.state == 1, 40, np.where(s.state == 0, -40, 0)).astype(np.int8)
        for n, s in (("a", own), ("b", b))
    }
    fused = fuse_aligned(q["a"], [(q["b"], truth("r1", "r2"))], origin=own.origin, resolution=0.1)
    occ = fused > 20
    truth_occ = full_in_a.state == 1
    # Walls of the right half (seen only by b) land on the truth's walls
    right = np.zeros_like(occ)
    right[:, occ.shape[1] // 2 :] = True
    hit = (occ & truth_occ).sum() / max(occ.sum(), 1)
    assert hit > 0.9
    assert (occ & ~(own.state == 1)).sum() > 0.3 * occ.sum()  # b added walls own lacked


def test_a_teammate_s_pose_is_re_expressed_in_own_frame() -> None:
    t = truth("r1", "r2")
    x, y, yaw = pose_in(t, (1.0, 2.0, 0.5))
    world = se2.apply(POSES["r2"], np.array([[1.0, 2.0]]))[0]
    expect = se2.apply(se2.inverse(POSES["r1"]), world[None])[0]
    assert np.allclose((x, y), expect)
    assert math.isclose(se2.wrap(yaw - (0.5 + math.radians(-152.0))), 0.0, abs_tol=1e-9)


# --------------------------------------------------------------------------- world side


def config(**robots: object) -> Config:
    return Config.model_validate({"robots": robots})


def test_the_world_tells_each_robot_its_own_origin_and_keeps_the_truth() -> None:
    cfg = config(shared_frame=False)
    start = (3.0, -2.0, 0.1, 0.0, 0.0, 1.2)
    believed = world_frames.believed_start(cfg, "r1", start, episode=0)
    assert believed == (0.0, 0.0, 0.1, 0.0, 0.0, 0.0)
    t = world_frames.world_from_frame(start, believed)
    assert np.allclose(t, se2.se2(3.0, -2.0, 1.2))
    rough = config(start_pose_error=(0.5, 3.0))
    noisy = world_frames.believed_start(rough, "r1", start, episode=0)
    assert noisy != start and noisy == world_frames.believed_start(rough, "r1", start, episode=0)
    assert rough.robots.own_frames and not config().robots.own_frames


def test_a_rejoining_robot_is_told_its_pose_in_its_own_frame() -> None:
    cfg = config(shared_frame=False)
    start = (3.0, -2.0, 0.1, 0.0, 0.0, 1.2)
    t_w_f = world_frames.world_from_frame(
        start, world_frames.believed_start(cfg, "r1", start, episode=0)
    )
    # At its start: its own origin; 2 m ahead of it and turned 0.3 rad: (2, 0, 0.3)
    assert np.allclose(world_frames.pose_in_frame(start, t_w_f), (0, 0, 0.1, 0, 0, 0))
    ahead = (3.0 + 2 * math.cos(1.2), -2.0 + 2 * math.sin(1.2), 0.1, 0.0, 0.0, 1.5)
    assert np.allclose(world_frames.pose_in_frame(ahead, t_w_f), (2.0, 0, 0.1, 0, 0, 0.3))


def test_a_robot_map_in_its_frame_lands_on_the_world_lattice() -> None:
    scene = building(seed=11)
    window = (-12.5, -8.5, 12.5, 8.5)
    in_frame = scene.observe(POSES["r2"], window)
    in_world = scene.observe(np.eye(3), window)
    msg = LocalMap(
        robot="r2",
        stamp=1.0,
        seq=1,
        origin=list(in_frame.origin),
        resolution=0.1,
        shape=list(in_frame.state.shape),
        state=pack_layer(in_frame.state),
        traversable=pack_layer(in_frame.state),
    )
    out = world_frames.map_to_world(
        msg, POSES["r2"], world_origin=in_world.origin, world_shape=in_world.state.shape
    )
    state = unpack_layer(out.state, out.shape)
    known = (state >= 0) & (in_world.state >= 0)
    assert known.sum() > 0.9 * (in_world.state >= 0).sum()
    assert (state[known] == in_world.state[known]).mean() > 0.97


def test_the_world_scores_accepted_transforms_and_counts_false_merges() -> None:
    scores = world_frames.FrameScores(dict(POSES))
    good = se2.xyyaw(truth("r1", "r2") @ se2.se2(0.05, 0.0, math.radians(0.5)))
    bad = se2.xyyaw(truth("r1", "r3") @ se2.se2(2.0, 0.0, 0.0))
    scores.absorb(
        FrameReport(
            robot="r1",
            stamp=5.0,
            a=["r1", "r1", "r9"],
            b=["r2", "r3", "r1"],
            xyyaw=np.array([good, bad, (0, 0, 0)]),
            confidence=np.array([0.8, 0.4, 0.5]),
            accepted_at=np.array([2.0, 4.0, 1.0]),
        )
    )
    out = scores.summary(config(shared_frame=False))
    assert out["accepted"] == 2 and out["false_merges"] == 1 and out["rejected_reports"] == 1
    r12 = out["transforms"][0]
    assert (r12["a"], r12["b"], r12["false_merge"]) == ("r1", "r2", False)
    assert math.isclose(r12["error_m"], 0.05, abs_tol=1e-6)
    assert math.isclose(r12["error_deg"], 0.5, abs_tol=1e-6)
    assert out["first_accepted_s"] == {"r1-r2": 2.0, "r1-r3": 4.0}


def test_an_own_frame_map_holds_the_world_from_any_start_facing_any_way() -> None:
    """The map a robot keeps in its own frame, and the team lattice it is published on, cover
    every corner of the world whatever the start and its heading: a robot in a corner facing
    the far one sees it a diagonal ahead, past twice the world's side."""
    from robot_agent.exchange import GridSpec
    from robot_agent.mapping.grid import GridGeometry
    from robot_agent.perception import mapping_config
    from usar_swarm.base.config.loader import load_config, robot_model
    from usar_swarm.base.config.mapping import map_extent_m, world_bounds

    w, h = 30.0, 20.0
    corners = np.array([(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)])
    for shared in (False, True):
        cfg = load_config(overrides={"world.size_m": [w, h], "robots.shared_frame": shared})
        mapping = mapping_config(cfg, robot_model(cfg), 0.3)
        assert mapping.bounds is not None
        # The map's grid and the team lattice are one (the map is published as it is)
        geometry = GridGeometry.from_bounds(mapping.bounds, mapping.resolution_m)
        spec = GridSpec.for_world(map_extent_m(cfg), resolution_m=mapping.resolution_m)
        assert geometry.shape == spec.shape and np.allclose(geometry.origin, spec.origin_xy)
        if shared:  # the world frame: the world's own bounds, as ever
            assert mapping.bounds == world_bounds((w, h))
            continue
        x0, y0, x1, y1 = mapping.bounds
        for sx, sy in [*corners * 0.9, (0.0, 0.0), (5.0, -3.0)]:
            for yaw in np.radians(np.arange(0.0, 360.0, 7.5)):
                seen = se2.apply(se2.inverse(se2.se2(sx, sy, yaw)), corners)
                inside = (seen[:, 0] > x0) & (seen[:, 0] < x1)
                inside &= (seen[:, 1] > y0) & (seen[:, 1] < y1)
                assert inside.all(), (sx, sy, math.degrees(yaw), seen)
