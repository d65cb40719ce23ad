"""Relative pose of two robots' maps with no initial guess, refusals, and the frame graph."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from robot_agent.frames.graph import FrameGraph
from robot_agent.frames.registration import Match, Submap, register, warp_into
from robot_agent.mapping.export import load_map_server
from tests.unit.frames_scenes import building, corridor, long_wall, symmetric_room
from usar_swarm.base import se2

DATA = Path(__file__).parent / "data"


def errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    dt, dr = se2.difference(estimate, truth)
    return dt, math.degrees(dr)


def assert_found(match: Match, truth: np.ndarray) -> None:
    """Accepted, within a fifth of a metre and two degrees of ``truth``."""
    assert match.accepted, match.reason
    dt, dr = errors(match.transform, truth)
    assert dt < 0.2 and dr < 2.0, (dt, dr)


# --------------------------------------------------------------------------- synthetic maps


@pytest.mark.parametrize(
    ("pose_a", "pose_b"),
    [
        ((0.0, 0.0, 0.0), (3.0, -2.0, math.radians(37.0))),
        ((-8.0, 1.0, math.radians(-20.0)), (6.5, 4.0, math.radians(171.0))),
        ((2.0, -5.0, math.radians(95.0)), (-3.0, 2.5, math.radians(-118.0))),
    ],
)
def test_overlapping_building_maps_register_within_a_fifth_of_a_metre_and_two_degrees(
    pose_a: tuple[float, float, float], pose_b: tuple[float, float, float]
) -> None:
    scene = building(seed=3)
    t_w_a, t_w_b = se2.se2(*pose_a), se2.se2(*pose_b)
    a = scene.observe(t_w_a, (-12.5, -8.5, 3.0, 8.5))
    b = scene.observe(t_w_b, (-3.0, -8.5, 12.5, 8.5))
    match = register(a, b)
    assert match.accepted, match.reason
    dt, dr = errors(match.transform, se2.inverse(t_w_a) @ t_w_b)
    assert dt < 0.2 and dr < 2.0, (dt, dr)
    assert 0.0 < match.confidence <= 1.0


def test_a_map_with_itself_in_another_frame_registers_with_high_confidence() -> None:
    scene = building(seed=5)
    window = (-12.5, -8.5, 12.5, 8.5)
    t_w_b = se2.se2(-1.5, 2.0, math.radians(-64.0))
    match = register(scene.observe(np.eye(3), window), scene.observe(t_w_b, window))
    assert match.accepted, match.reason
    dt, dr = errors(match.transform, t_w_b)
    assert dt < 0.2 and dr < 2.0, (dt, dr)
    assert match.confidence > 0.5


def test_maps_that_share_too_little_are_refused() -> None:
    scene = building(seed=3)
    a = scene.observe(np.eye(3), (-12.5, -8.5, -5.0, 8.5))
    b = scene.observe(se2.se2(1.0, 1.0, 0.5), (5.0, -8.5, 12.5, 8.5))
    match = register(a, b)
    assert not match.accepted
    assert match.confidence == 0.0


def test_a_featureless_corridor_is_refused_as_ambiguous() -> None:
    scene = corridor()
    a = scene.observe(np.eye(3), (-16.0, -2.0, 4.0, 2.0))
    b = scene.observe(se2.se2(2.0, 3.0, math.radians(50.0)), (-4.0, -2.0, 16.0, 2.0))
    match = register(a, b)
    assert not match.accepted
    assert match.reason == "ambiguous"
    assert match.ambiguity > 0.8


def test_a_room_that_looks_the_same_after_a_half_turn_is_refused() -> None:
    scene = symmetric_room()
    window = (-6.0, -4.0, 6.0, 4.0)
    match = register(
        scene.observe(np.eye(3), window), scene.observe(se2.se2(1.0, -2.0, 0.7), window)
    )
    assert not match.accepted
    assert match.reason == "ambiguous"
    # The rival is the half turn of the best
    assert any(abs(se2.difference(match.transform, r)[1] - math.pi) < 0.1 for r in match.rivals)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_wall_seen_from_one_side_does_not_lie_on_itself_back_to_back(seed: int) -> None:
    # Both robots saw the same side of a long wall and the clutter before it, overlapping
    # 9 m of it. Half turned about the wall, b's 13.5 m of wall lies cell for cell on a's
    # (its known side facing a's unknown one): more wall on wall than the true match has, and
    # nothing else overlapping. That sliver must neither win nor stand as a rival.
    scene = long_wall(seed)
    t_w_a, t_w_b = se2.se2(-2.0, -1.0, 0.3), se2.se2(5.0, -2.0, math.radians(-70.0))
    a = scene.observe(t_w_a, (-12.5, -4.0, 8.0, 0.1))
    b = scene.observe(t_w_b, (-1.0, -4.0, 12.5, 0.1))
    assert_found(register(a, b), se2.inverse(t_w_a) @ t_w_b)


def test_maps_of_different_resolutions_are_an_error() -> None:
    a = Submap(np.zeros((10, 10), np.int8), (0.0, 0.0), 0.1)
    b = Submap(np.zeros((10, 10), np.int8), (0.0, 0.0), 0.05)
    with pytest.raises(ValueError, match="maps differ in resolution: 0.1 vs 0.05"):
        register(a, b)


# --------------------------------------------------------------------------- recorded maps


def recorded(name: str) -> Submap:
    """A map_server map a robot of a run saved."""
    ros = load_map_server(DATA / f"{name}.yaml")
    return Submap(ros.state(), (ros.origin[0], ros.origin[1]), ros.resolution)


def rigid_copy(m: Submap, t_m_copy: np.ndarray, keep: np.ndarray) -> Submap:
    """``m``'s cells where ``keep`` holds, re-expressed in a frame ``copy`` (nearest cell)."""
    part = Submap(np.where(keep, m.state, -1).astype(np.int8), m.origin, m.resolution)
    rows, cols = m.state.shape
    side = math.hypot(rows, cols) * m.resolution
    frame = Submap(
        np.full((round(side / m.resolution),) * 2, -1, np.int8), (-side / 2,) * 2, m.resolution
    )
    return Submap(warp_into(frame, part, se2.inverse(t_m_copy)), frame.origin, frame.resolution)


def test_two_parts_of_a_recorded_building_map_register_with_no_guess() -> None:
    full = recorded("building30_r1")
    # Two overlapping parts of what the robot saw: its left 65 % and its right 65 %
    _, col = np.indices(full.state.shape)
    known = np.flatnonzero((full.state != -1).any(axis=0))
    c0, span = known.min(), known.max() - known.min()
    left, right = col < c0 + 0.65 * span, col > c0 + 0.35 * span
    a = Submap(np.where(left, full.state, -1).astype(np.int8), full.origin, full.resolution)
    t_a_b = se2.se2(4.0, -3.0, math.radians(128.0))
    b = rigid_copy(full, t_a_b, right)
    match = register(a, b)
    assert match.accepted, match.reason
    dt, dr = errors(match.transform, t_a_b)
    assert dt < 0.2 and dr < 2.0, (dt, dr)


def recorded_pair_truth() -> np.ndarray:
    meta = yaml.safe_load((DATA / "frames_demo_truth.yaml").read_text())
    return se2.se2(*meta["T_r1_r2"])


@pytest.mark.parametrize("turn_deg", [0.0, 143.0])
def test_two_robots_recorded_maps_in_their_own_frames_register_with_no_guess(
    turn_deg: float,
) -> None:
    a, b = recorded("frames_demo_r1"), recorded("frames_demo_r2")
    # r2's map as saved, or re-expressed in a frame turned and moved further
    t_b_c = se2.se2(-2.0, 1.5, math.radians(turn_deg))
    c = b if turn_deg == 0.0 else rigid_copy(b, t_b_c, b.state >= -1)
    truth = recorded_pair_truth() if turn_deg == 0.0 else recorded_pair_truth() @ t_b_c
    match = register(a, c)
    assert match.accepted, match.reason
    dt, dr = errors(match.transform, truth)
    assert dt < 0.2 and dr < 2.0, (dt, dr)


def scatter_truth(a: str, b: str) -> np.ndarray:
    starts = yaml.safe_load((DATA / "frames_scatter_truth.yaml").read_text())
    return se2.inverse(se2.se2(*starts[a])) @ se2.se2(*starts[b])


def test_recorded_maps_whose_outer_walls_lie_back_to_back_register_on_the_true_match() -> None:
    # r3's and r2's maps at 48 s of a scatter run: the true match overlaps 77 m2; laying r2's
    # outer wall on r3's at a quarter turn matches more wall cell for cell, and nothing else
    a, b = recorded("frames_scatter48_r3"), recorded("frames_scatter48_r2")
    assert_found(register(a, b), scatter_truth("r3", "r2"))


def test_recorded_maps_that_match_only_along_one_wall_are_refused() -> None:
    # r1's small map at 24 s (a stretch of the outer wall and a few obstacles) laid along r2's
    # outer wall at a quarter turn overlaps more than the truth does; it puts a quarter of
    # r1's occupied cells on r2's free space and matches under 20 m of wall (either refuses)
    a, b = recorded("frames_scatter24_r2"), recorded("frames_scatter24_r1")
    match = register(a, b)
    assert not match.accepted, errors(match.transform, scatter_truth("r2", "r1"))


# --------------------------------------------------------------------------- frame graph


def test_transforms_chain_through_a_teammate() -> None:
    t_ab, t_bc = se2.se2(2.0, 1.0, 0.3), se2.se2(-1.0, 4.0, -1.2)
    g = FrameGraph()
    assert g.add("a", "b", t_ab, confidence=0.8, stamp=1.0) == "new"
    assert g.transform("a", "c") is None
    assert g.add("c", "b", se2.inverse(t_bc), confidence=0.5, stamp=2.0) == "new"
    t_ac = g.transform("a", "c")
    assert t_ac is not None
    assert errors(t_ac, t_ab @ t_bc) < (1e-9, 1e-6)
    assert errors(g.transform("c", "a"), se2.inverse(t_ab @ t_bc)) < (1e-9, 1e-6)  # type: ignore[arg-type]
    assert g.confidence("a", "c") == pytest.approx(0.4)
    assert g.aligned("a") == {"b", "c"}
    assert g.path("a", "c") == ["a", "b", "c"]


def test_a_consistent_estimate_refines_and_an_inconsistent_one_is_rejected() -> None:
    g = FrameGraph()
    g.add("a", "b", se2.se2(2.0, 0.0, 0.0), confidence=0.6, stamp=1.0)
    assert g.add("a", "b", se2.se2(2.1, 0.0, 0.02), confidence=0.6, stamp=2.0) == "refined"
    t = g.transform("a", "b")
    assert t is not None
    x, y, yaw = se2.xyyaw(t)
    assert x == pytest.approx(2.05) and yaw == pytest.approx(0.01)
    assert g.confidence("a", "b") == pytest.approx(1 - 0.4 * 0.4)
    # Far off, and less confident than what is held: refused, the edge stands
    assert g.add("a", "b", se2.se2(5.0, 0.0, 0.0), confidence=0.5, stamp=3.0) == "rejected"
    assert se2.xyyaw(g.transform("a", "b"))[0] == pytest.approx(2.05)  # type: ignore[arg-type]
    assert g.outcomes == {"new": 1, "refined": 1, "rejected": 1}


def test_an_inconsistent_direct_estimate_against_a_chain_is_rejected() -> None:
    g = FrameGraph()
    g.add("a", "b", se2.se2(1.0, 0.0, 0.0), confidence=0.9, stamp=1.0)
    g.add("b", "c", se2.se2(1.0, 0.0, 0.0), confidence=0.9, stamp=1.0)
    assert g.add("a", "c", se2.se2(2.0, 0.1, 0.01), confidence=0.5, stamp=2.0) == "new"
    assert g.add("a", "c", se2.se2(-3.0, 0.0, 0.0), confidence=0.99, stamp=3.0) == "rejected"


def test_a_more_confident_estimate_replaces_a_weak_lone_edge() -> None:
    g = FrameGraph()
    g.add("a", "b", se2.se2(1.0, 0.0, 0.0), confidence=0.2, stamp=1.0)
    assert g.add("a", "b", se2.se2(4.0, 0.0, 1.0), confidence=0.7, stamp=2.0) == "replaced"
    assert se2.xyyaw(g.transform("a", "b"))[0] == pytest.approx(4.0)  # type: ignore[arg-type]


def test_a_reported_edge_is_held_as_reported_unless_the_chain_contradicts_it() -> None:
    g = FrameGraph()
    assert g.put("a", "b", se2.se2(1.0, 0.0, 0.0), confidence=0.6, stamp=1.0) == "new"
    assert g.put("a", "b", se2.se2(1.1, 0.0, 0.0), confidence=0.7, stamp=2.0) == "replaced"
    assert g.confidence("a", "b") == pytest.approx(0.7)  # replaced, not added up
    assert se2.xyyaw(g.transform("a", "b"))[0] == pytest.approx(1.1)  # type: ignore[arg-type]
    g.add("b", "c", se2.se2(1.0, 0.0, 0.0), confidence=0.9, stamp=2.0)
    g.add("a", "d", se2.se2(0.0, 1.0, 0.0), confidence=0.9, stamp=2.0)
    g.add("d", "c", se2.se2(2.1, -1.0, 0.0), confidence=0.9, stamp=2.0)
    # a–b is now also implied by a–d–c–b: a report far from that chain is refused
    assert g.put("a", "b", se2.se2(5.0, 0.0, 0.0), confidence=0.9, stamp=3.0) == "rejected"
    assert se2.xyyaw(g.transform("a", "b"))[0] == pytest.approx(1.1, abs=0.01)  # type: ignore[arg-type]


def test_bad_edges_are_errors() -> None:
    g = FrameGraph()
    with pytest.raises(ValueError, match="an edge needs two frames, got 'a' twice"):
        g.add("a", "a", np.eye(3), confidence=0.5, stamp=0.0)
    with pytest.raises(ValueError, match=r"confidence must be in \(0, 1\], got 0.0"):
        g.add("a", "b", np.eye(3), confidence=0.0, stamp=0.0)
