"""Victims: placement in generated worlds, thermal detection geometry on real PyBullet scenes
cast with the real casters, the position error model, and the agents' deduplication."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_agent.victims import Report, VictimBook, dedupe, reports_of
from usar_swarm.base.codec import decode_strict, encode
from usar_swarm.base.config.models import WorldConfig
from usar_swarm.base.config.victims import ThermalConfig
from usar_swarm.base.messages import KnownVictims
from world_server.sensors.casters import make_caster
from world_server.sensors.thermal import detect, victim_targets
from world_server.world import generate_world
from world_server.world.footprint import obstacle_footprints, polygon_distance, wall_footprints
from world_server.world.scene import build_scene
from world_server.world.spec import Obstacle, Part, WorldSpec
from world_server.world.victims import VICTIM_KIND, lying_parts, victims_of

LEVEL = np.eye(3)  # camera axes = world axes: looking along +x
EYE = np.array([0.0, 0.0, 0.4])


def _world(*, wall: bool, victim_x: float = 4.0) -> WorldSpec:
    """A 20 x 20 m room with a victim lying across the camera's view at x = victim_x, and
    optionally a wall (2 m high, 4 m wide) halfway, hiding it."""
    spec = WorldSpec.empty((20.0, 20.0), wall_height_m=2.0)
    if wall:
        spec.walls.append(Part.box(0.1, 2.0, 1.0, x=victim_x / 2, y=0.0))
    spec.obstacles.append(Obstacle(VICTIM_KIND, victim_x, 0.0, math.pi / 2, lying_parts()))
    return spec


def _detect(client: int, spec: WorldSpec, backend: str, *, seed: int = 0, **cfg_kw):
    build_scene(client, spec)
    caster = make_caster(backend, client)
    cfg = ThermalConfig(false_positive_rate_hz=0.0, **cfg_kw)
    targets = victim_targets(victims_of(spec), samples_per_m=cfg.samples_per_m)
    return detect(
        cfg,
        targets,
        position=EYE,
        rotation=LEVEL,
        base_pose=(0.0, 0.0, 0.0),
        caster=caster,
        exclude_robot=None,
        rng=np.random.default_rng(seed),
    )


@pytest.mark.parametrize("backend", ["bullet", "embree"])
def test_a_victim_in_view_within_range_is_seen(client: int, backend: str) -> None:
    found = _detect(client, _world(wall=False), backend)
    assert [s.victim for s in found] == ["v1"]
    assert found[0].share > 0.9  # nothing hides the side facing the camera
    assert math.hypot(found[0].xy_base[0] - 4.0, found[0].xy_base[1]) < 0.5


@pytest.mark.parametrize("backend", ["bullet", "embree"])
def test_a_victim_fully_behind_a_wall_is_never_seen(client: int, backend: str) -> None:
    spec = _world(wall=True)
    for seed in range(20):
        assert _detect(client, spec, backend, seed=seed) == []


def test_a_victim_beyond_range_or_outside_the_field_of_view_is_not_seen(client: int) -> None:
    spec = _world(wall=False, victim_x=7.0)
    assert _detect(client, spec, "embree", range_m=6.0) == []
    # Turned away: the victim lies 90 degrees to the side of a 57-degree camera
    build_scene(client, spec)
    caster = make_caster("embree", client)
    cfg = ThermalConfig(false_positive_rate_hz=0.0)
    turned = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # forward = +y
    targets = victim_targets(victims_of(spec), samples_per_m=cfg.samples_per_m)
    kw = dict(base_pose=(0.0, 0.0, 0.0), caster=caster, exclude_robot=None)
    assert (
        detect(cfg, targets, position=EYE, rotation=turned, rng=np.random.default_rng(0), **kw)
        == []
    )


def test_a_partly_hidden_victim_is_seen_by_its_visible_share(client: int) -> None:
    """A box hides about half of the victim's long side: seen at a share near one half, not
    at a threshold above it."""
    spec = _world(wall=False)
    spec.obstacles.append(Obstacle("crate", 2.0, -0.45, 0.0, (Part.box(0.2, 0.45, 0.6),)))
    half = _detect(client, spec, "embree")
    assert len(half) == 1 and 0.25 < half[0].share < 0.75
    assert _detect(client, spec, "embree", min_visible_share=0.8) == []


def test_range_error_grows_with_distance() -> None:
    """The error model: std = range_noise_m + range_noise_per_m x range, and the measured
    positions scatter by it (measured over many draws at 2 m and 8 m)."""
    from world_server.sensors.thermal import _measured

    cfg = ThermalConfig(bearing_noise_deg=0.0)
    assert cfg.range_std_m(8.0) > cfg.range_std_m(2.0)
    assert cfg.range_std_m(0.0) == pytest.approx(cfg.range_noise_m)
    rng = np.random.default_rng(3)
    spreads = []
    for r in (2.0, 8.0):
        xs = [
            _measured(cfg, "v", np.array([r, 0.0, 0.0]), 1.0, (0, 0, 0), rng).xy_base[0]
            for _ in range(4000)
        ]
        assert np.mean(xs) == pytest.approx(r, abs=0.01)
        spreads.append(float(np.std(xs)))
        assert spreads[-1] == pytest.approx(cfg.range_std_m(r), rel=0.08)
    assert spreads[1] > 2 * spreads[0]


def test_detections_are_relative_to_the_robot_base() -> None:
    from world_server.sensors.thermal import _measured

    cfg = ThermalConfig(range_noise_m=0.0, range_noise_per_m=0.0, bearing_noise_deg=0.0)
    s = _measured(
        cfg, "v", np.array([1.0, 3.0, 0.0]), 1.0, (1.0, 1.0, math.pi / 2), np.random.default_rng(0)
    )
    assert s.xy_base == pytest.approx((2.0, 0.0), abs=1e-9)


def test_a_victim_reported_twice_is_one_victim() -> None:
    book = VictimBook("r1", merge_radius_m=1.0, confirm_hits=2)
    report = Report("r2#1", 3.0, 4.0, 10.0, 1, 2)
    assert book.merge([report]) == 1
    assert book.merge([report]) == 0  # idempotent
    assert len(book.victims()) == 1
    # Another robot's report of the same victim a little off: still one victim
    book.merge([Report("r3#1", 3.4, 4.2, 12.0, 1, 3)])
    victims = book.victims()
    assert len(victims) == 1 and victims[0].reports == ("r2#1", "r3#1")
    assert victims[0].first_seen == 10.0
    # A report 3 m away is a second victim
    book.merge([Report("r3#2", 6.0, 4.0, 13.0, 1, 2)])
    assert len(book.victims()) == 2


def test_own_detections_confirm_refine_and_do_not_duplicate_known_victims() -> None:
    book = VictimBook("r1", merge_radius_m=1.0, confirm_hits=2)
    book.add_detection(1.0, 1.0, 1.0)
    assert book.reports == {}  # one detection is only a candidate
    book.add_detection(1.2, 1.0, 1.2)
    assert list(book.reports) == ["r1#1"] and book.reports["r1#1"].first_seen == 1.2
    book.add_detection(1.4, 1.0, 1.4)
    r = book.reports["r1#1"]
    assert (r.version, r.hits) == (2, 3) and r.x == pytest.approx(1.2)
    # A teammate's victim seen again adds no report of ours
    book.merge([Report("r2#1", 5.0, 5.0, 2.0, 1, 2)])
    book.add_detection(5.1, 5.0, 3.0)
    book.add_detection(5.1, 5.1, 3.1)
    assert sorted(book.reports) == ["r1#1", "r2#1"]


def test_spurious_detections_minutes_apart_never_confirm_a_victim() -> None:
    """Three detections within a metre of each other, a minute apart each: a victim in view
    is seen frame after frame, so these are three spurious ones, not a victim."""
    book = VictimBook("r1")
    for t, (x, y) in zip((10.0, 70.0, 130.0), ((3.0, 3.0), (3.5, 3.2), (3.2, 2.8)), strict=True):
        book.add_detection(x, y, t, std_m=0.2)
    assert book.reports == {}
    # The same three in consecutive frames are a victim
    for k, (x, y) in enumerate(((3.0, 3.0), (3.5, 3.2), (3.2, 2.8))):
        book.add_detection(x, y, 200.0 + k / 8.7, std_m=0.2)
    assert list(book.reports) == ["r1#1"] and book.reports["r1#1"].hits == 3


def test_detections_of_one_frame_count_once() -> None:
    book = VictimBook("r1", confirm_hits=2)
    book.add_detection(3.0, 3.0, 5.0, std_m=0.1)
    book.add_detection(3.2, 3.0, 5.0, std_m=0.1)  # the same frame: one look, not two
    assert book.reports == {}
    book.add_detection(3.1, 3.0, 5.1, std_m=0.1)
    assert list(book.reports) == ["r1#1"]


def test_the_candidate_gate_scales_with_the_cameras_position_error() -> None:
    """Two detections 0.9 m apart: separate spots when the camera is precise (near), one spot
    when each lies within its error of the other (far)."""
    camera = ThermalConfig()
    near, far = camera.position_std_m(1.0), camera.position_std_m(8.0)
    assert far > 2.5 * near
    assert camera.position_std_m(8.0) > camera.range_std_m(8.0)  # the bearing error adds
    for std, spots in ((near, 2), (far, 1)):
        book = VictimBook("r1", gate_slack_m=0.3)
        book.add_detection(2.0, 0.0, 1.0, std_m=std)
        book.add_detection(2.9, 0.0, 1.1, std_m=std)
        assert len(book.candidates) == spots, std
    # A report's position weighs near detections above far ones
    book = VictimBook("r1", confirm_hits=2)
    book.add_detection(4.0, 0.0, 1.0, std_m=near)
    book.add_detection(5.0, 0.0, 1.1, std_m=far)
    assert book.reports["r1#1"].x < 4.1


def test_a_camera_with_the_false_positive_model_confirms_only_the_victim(client: int) -> None:
    """Five minutes of frames at 8.7 Hz from a camera that sees one victim 4 m ahead about a
    third of the time, with spurious detections at 15 times the default rate: the book holds
    one report, at the victim. A looser confirmation (any two detections within the merge
    radius, however far apart in time) makes victims of spurious ones on the same stream."""
    spec = _world(wall=False)
    build_scene(client, spec)
    caster = make_caster("embree", client)
    cfg = ThermalConfig(false_positive_rate_hz=0.3)
    targets = victim_targets(victims_of(spec), samples_per_m=cfg.samples_per_m)
    rng = np.random.default_rng(7)
    honest = VictimBook("r1")
    loose = VictimBook("r1", confirm_hits=2, confirm_window_s=1e9, gate_slack_m=1.5)
    spurious = 0
    for k in range(int(300 * cfg.rate_hz)):
        t = k / cfg.rate_hz
        # The robot turns slowly to and fro on the spot
        yaw = 0.5 * math.pi * math.sin(2 * math.pi * t / 60.0)
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        frame = detect(
            cfg, targets, position=EYE, rotation=rot, base_pose=(0.0, 0.0, yaw),
            caster=caster, exclude_robot=None, rng=rng,
        )  # fmt: skip
        for sighting in frame:
            spurious += sighting.victim is None
            fx, fy = sighting.xy_base
            x, y = c * fx - s * fy, s * fx + c * fy
            std = cfg.position_std_m(math.hypot(fx, fy))
            for book in (honest, loose):
                book.add_detection(x, y, t, std_m=std)
    assert spurious >= 60
    [victim] = honest.victims()
    assert math.hypot(victim.x - 4.0, victim.y) < 0.3
    assert len(loose.victims()) > 1


def test_merging_is_order_independent_and_newer_versions_win() -> None:
    reports = [
        Report("r2#1", 0.0, 0.0, 1.0, 1, 2),
        Report("r2#1", 0.2, 0.0, 1.0, 3, 4),
        Report("r3#1", 0.5, 0.3, 2.0, 1, 2),
        Report("r3#2", 9.0, 9.0, 4.0, 1, 2),
    ]
    views = []
    for order in ([0, 1, 2, 3], [3, 2, 1, 0], [1, 3, 0, 2]):
        book = VictimBook("r1")
        for k in order:
            book.merge([reports[k]])
        assert book.reports["r2#1"].version == 3
        views.append(book.victims())
    assert views[0] == views[1] == views[2] and len(views[0]) == 2
    assert dedupe(reports[1:], radius_m=1.0) == views[0]


def test_known_victims_round_trip_the_wire() -> None:
    book = VictimBook("r1")
    book.merge([Report("r2#1", 1.5, -2.0, 3.0, 2, 5)])
    msg = decode_strict(encode(book.message(stamp=4.0, episode=0)), KnownVictims)
    assert reports_of(msg) == [Report("r2#1", 1.5, -2.0, 3.0, 2, 5)]


def test_generated_victims_are_placed_apart_without_overlap() -> None:
    cfg = WorldConfig(size_m=(14.0, 14.0), obstacles={"density": 0.03}, victims={"count": 6})
    spec = generate_world(cfg, seed=4, robot_radius_m=0.25)
    victims = victims_of(spec)
    assert len(victims) == 6
    assert [n["id"] for n in spec.info["victims"]] == [v.id for v in victims]
    others = [o for o in spec.obstacles if o.kind != VICTIM_KIND]
    for v in victims:
        mine = [f.polygon() for f in obstacle_footprints(v.body)]
        for o in others:
            for f in obstacle_footprints(o):
                assert min(polygon_distance(p, f.polygon()) for p in mine) > 0.005
        for w in wall_footprints(spec):
            assert min(polygon_distance(p, w.polygon()) for p in mine) > 0.005
    xy = np.array([v.xy for v in victims])
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    assert d[np.triu_indices(6, 1)].min() >= cfg.victims.min_separation_m
    # Same seed, same victims; a world file keeps them
    again = generate_world(cfg, seed=4, robot_radius_m=0.25)
    assert [v.xy for v in victims_of(again)] == [v.xy for v in victims]
    assert victims_of(WorldSpec.from_json(spec.to_json())) == victims


def test_victims_keep_out_of_doorways_so_every_room_stays_reachable() -> None:
    # The building of the victims' e2e run; at seed 1 a victim used to lie along the wall in
    # the mouth of the one doorway to two rooms, which no planner then passed
    cfg = WorldConfig(
        kind="building",
        size_m=(20.0, 20.0),
        building={"door_closed_share": 0.2, "collapse_share": 0.15, "clutter": 0.06},
        victims={"count": 5},
    )
    radius = 0.333
    spec = generate_world(cfg, seed=1, robot_radius_m=radius)
    rep = spec.info["building"]
    t = rep["interior_wall_thickness_m"]
    mouths = []  # a robot (with a little padding) standing square in each doorway's mouth
    for d in rep["door_list"]:
        along, across = d["width_m"] / 2, t / 2 + 2 * radius + 0.05
        hx, hy = (across, along) if d["vertical"] else (along, across)
        x, y = d["x"], d["y"]
        mouths.append(
            np.array([(x - hx, y - hy), (x + hx, y - hy), (x + hx, y + hy), (x - hx, y + hy)])
        )
    assert len(mouths) >= 5
    for v in victims_of(spec):
        for f in obstacle_footprints(v.body):
            assert min(polygon_distance(f.polygon(), m) for m in mouths) > 0.0, (v.id, v.xy)


def test_victims_leave_the_rest_of_the_world_alone() -> None:
    plain = generate_world(
        WorldConfig(size_m=(12.0, 12.0), obstacles={"density": 0.03}), seed=5, robot_radius_m=0.25
    )
    with_v = generate_world(
        WorldConfig(size_m=(12.0, 12.0), obstacles={"density": 0.03}, victims={"count": 3}),
        seed=5,
        robot_radius_m=0.25,
    )
    assert with_v.obstacles[: len(plain.obstacles)] == plain.obstacles
    assert len(victims_of(with_v)) == 3 and victims_of(plain) == []


def test_frames_and_lists_without_entries_cross_the_wire() -> None:
    from usar_swarm.base.messages import ThermalDetections

    frame = ThermalDetections(
        robot="r1", stamp=1.0, seq=1, xy=np.zeros((0, 2), np.float32), share=np.zeros(0, np.float32)
    )
    assert decode_strict(encode(frame), ThermalDetections).xy.shape == (0, 2)
    empty = VictimBook("r1").message(stamp=0.0, episode=0)
    assert reports_of(decode_strict(encode(empty), KnownVictims)) == []


def test_the_world_scores_who_knew_which_victim_when() -> None:
    from world_server.victims import VictimScore, match

    truth = {"v1": (0.0, 0.0), "v2": (5.0, 0.0)}
    # One to one, nearest first: one estimate never finds two victims
    assert match(truth, [(0.3, 0.0), (0.2, 0.1)], radius_m=1.5) == {"v1": 1}
    score = VictimScore(truth, ["r1", "r2"])
    score.observe("r1", 10.0, [Report("r1#1", 0.2, 0.1, 9.0, 1, 2)])
    score.observe("r2", 11.0, [])
    score.observe("r2", 12.0, [Report("r1#1", 0.2, 0.1, 9.0, 1, 2)])  # heard over the radio
    score.observe(
        "r1", 20.0, [Report("r1#1", 0.2, 0.1, 9.0, 2, 3), Report("r1#2", 9, 9, 19.0, 1, 2)]
    )
    assert score.found(detected={"v1"}) == 1 and score.found(detected=set()) == 0
    s = score.summary(
        first_detected={"v1": (8.5, "r1")}, sensor_false_positives=4, sensor_error_m={"v1": 0.3}
    )
    assert s["per_victim"]["v1"]["sensor_error_m"] == 0.3
    assert (s["count"], s["found"], s["false_detections"]) == (2, 1, 1)
    assert s["time_to_find_all_s"] is None and s["time_all_known_to_all_s"] is None
    e = s["per_victim"]["v1"]
    assert e["known_by"] == {"r1": 10.0, "r2": 12.0} and e["first_known_s"] == 10.0
    assert e["error_m"] == pytest.approx(math.hypot(0.2, 0.1), abs=1e-4)
    assert s["per_victim"]["v2"]["first_known_s"] is None
    assert s["false_estimates"] == [[9.0, 9.0]] and s["sensor_false_positives"] == 4
    # An estimate near a victim no camera saw is no finding: it is a false detection
    blind = score.summary(first_detected={}, sensor_false_positives=0)
    assert blind["found"] == 0 and blind["false_detections"] == 2
