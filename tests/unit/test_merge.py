"""Map exchange: the team-map merge is a CRDT, exchanges converge, relays carry tiles on."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_agent.exchange import (
    GridSpec,
    MapDelta,
    MapExchange,
    PeerBeacon,
    TeamMap,
    TileUpdate,
    encode_tile,
)
from robot_agent.exchange.tiles import Q_MAX
from usar_swarm.base.codec import decode, encode
from usar_swarm.base.comm import Packet, Radio, make_link_model
from usar_swarm.base.config.models import CommConfig

SMALL = GridSpec(shape=(60, 70), tile_cells=16)  # 4 × 5 tiles, edge tiles padded


def tile_data(source: str, tile: int, version: int, variant: int = 0) -> bytes:
    """A tile that is a fixed function of its key, as the owner would have published."""
    seed = zlib.crc32(f"{source}/{tile}/{version}/{variant}".encode())
    rng = np.random.default_rng(seed)
    q = rng.integers(-40, 41, size=(16, 16)).astype(np.int8)
    q[rng.random((16, 16)) < 0.5] = 0
    return encode_tile(q)


keys = st.tuples(
    st.sampled_from(["a", "b", "c"]),
    st.integers(0, SMALL.n_tiles - 1),
    st.integers(1, 4),
    st.sampled_from([0, 0, 0, 1]),
)
updates_st = st.lists(keys, min_size=0, max_size=30).map(
    lambda ks: [TileUpdate(s, t, v, tile_data(s, t, v, x)) for s, t, v, x in ks]
)


def built(updates, fusion="sum") -> TeamMap:
    team = TeamMap(SMALL, fusion=fusion)
    team.apply(updates)
    return team


def reference_fused(updates, fusion="sum") -> np.ndarray:
    """The fused grid computed from scratch: latest (version, data) per key, each once."""
    latest: dict[tuple[str, int], tuple[int, bytes]] = {}
    for u in updates:
        latest[u.key] = max(latest.get(u.key, (0, b"")), (u.version, u.data))
    per_source: dict[str, np.ndarray] = {}
    for (source, tile), (_, data) in latest.items():
        grid = per_source.setdefault(source, np.zeros(SMALL.padded_shape, dtype=np.int32))
        rows, cols = SMALL.tile_slices(tile)
        grid[rows, cols] = np.frombuffer(zlib.decompress(data), dtype=np.int8).reshape(16, 16)
    if not per_source:
        return np.zeros(SMALL.shape, dtype=np.int32)
    stack = np.stack([per_source[s] for s in sorted(per_source)])
    if fusion == "sum":
        fused = np.clip(stack.sum(axis=0), -Q_MAX, Q_MAX)
    else:
        pick = np.argmax(2 * np.abs(stack) + (stack > 0), axis=0)
        fused = np.take_along_axis(stack, pick[None], axis=0)[0]
    return fused[: SMALL.shape[0], : SMALL.shape[1]]


# --------------------------------------------------------------------------- CRDT properties


@settings(max_examples=60, deadline=None)
@given(updates_st, st.sampled_from(["sum", "max_confidence"]))
def test_merge_equals_latest_version_counted_once(updates, fusion):
    assert np.array_equal(built(updates, fusion).fused_q(), reference_fused(updates, fusion))


@settings(max_examples=60, deadline=None)
@given(updates_st)
def test_merge_is_idempotent(updates):
    team = built(updates)
    once = team.exact_digest()
    assert team.apply(updates) == 0
    assert team.merge(built(updates)) == 0
    assert team.exact_digest() == once


@settings(max_examples=60, deadline=None)
@given(updates_st, st.randoms(use_true_random=False))
def test_merge_is_commutative(updates, rnd):
    shuffled = list(updates)
    rnd.shuffle(shuffled)
    a, b = built(updates), built(shuffled)
    assert a.exact_digest() == b.exact_digest() and a.entries() == b.entries()


@settings(max_examples=60, deadline=None)
@given(updates_st, updates_st, updates_st)
def test_merge_is_associative(x, y, z):
    left = built(x)
    left.merge(built(y))
    left.merge(built(z))
    yz = built(y)
    yz.merge(built(z))
    right = built(x)
    right.merge(yz)
    assert left.exact_digest() == right.exact_digest()
    assert left.entries() == right.entries() == built(x + y + z).entries()


def test_duplicates_and_old_versions_never_double_count():
    q = np.full((16, 16), 30, dtype=np.int8)
    v1 = TileUpdate("a", 2, 1, encode_tile(q))
    v2 = TileUpdate("a", 2, 2, encode_tile(q // 2))
    team = TeamMap(SMALL)
    assert team.apply([v2, v1, v2, v1]) == 1
    rows, cols = SMALL.tile_slices(2)
    assert np.all(team.fused_q()[rows, cols] == 15)
    # A second source adds its own evidence once, however often it arrives
    other = TileUpdate("b", 2, 7, encode_tile(q))
    team.apply([other, other])
    team.apply([other])
    assert np.all(team.fused_q()[rows, cols] == 45)


def test_bad_tiles_are_counted_not_merged():
    team = TeamMap(SMALL)
    bad = [
        TileUpdate("a", 0, 1, b"not zlib"),
        TileUpdate("a", 0, 1, zlib.compress(b"\x01" * 10)),
        TileUpdate("a", SMALL.n_tiles, 1, encode_tile(np.ones((16, 16), np.int8))),
        TileUpdate("a", 0, 0, encode_tile(np.ones((16, 16), np.int8))),
    ]
    assert team.apply(bad) == 0
    assert team.rejected["malformed"] == 4 and team.sources == []


# --------------------------------------------------------------------------- exchanges


def blob_map(grid: GridSpec, seed: int, *, share: float = 0.2) -> np.ndarray:
    """A plausible partial map: explored disks of free space with occupied walls inside."""
    rng = np.random.default_rng(seed)
    rows, cols = grid.shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    known = np.zeros(grid.shape, dtype=bool)
    r = max(rows, cols) * 0.08
    cy, cx = rng.uniform(0.2, 0.8) * rows, rng.uniform(0.2, 0.8) * cols
    while known.mean() < share:
        # Walk on and look around
        cy = np.clip(cy + rng.normal(0, r), 0, rows - 1)
        cx = np.clip(cx + rng.normal(0, r), 0, cols - 1)
        known |= (yy - cy) ** 2 + (xx - cx) ** 2 < r**2
    hits = rng.integers(1, 12, size=grid.shape)
    logodds = np.where(known, np.maximum(-0.4 * hits, -2.0), 0.0)
    walls = known & ((yy % 97 < 2) | (xx % 131 < 2) | (rng.random(grid.shape) < 0.01))
    logodds[walls] = np.minimum(0.85 * hits[walls], 3.5)
    return logodds.astype(np.float32)


def test_publish_versions_only_changed_tiles():
    ex = MapExchange(robot="a", grid=SMALL)
    local = np.zeros(SMALL.shape, dtype=np.float32)
    assert ex.publish_local(local) == []
    local[20, 40] = 1.0  # tile (1, 2) of 4 × 5
    assert ex.publish_local(local) == [7]
    assert ex.publish_local(local) == []
    local[59, 69] = -1.0  # the padded corner tile
    assert ex.publish_local(local) == [19]
    assert ex.team.version("a", 7) == 1 and ex.team.version("a", 19) == 2
    expected = np.rint(local / SMALL.quant_step)
    assert np.array_equal(ex.team.fused_q(), expected)


def exchange_round(robots, radio, table, *, t, budget=None, beacons=True):
    """Every robot sends every peer its delta (and beacon) through the radio."""
    for src in robots.values():
        for dst in robots.values():
            if src is dst:
                continue
            if beacons:
                beacon = src.beacon(stamp=t, pose=(0.0, 0.0, 0.0), goal=(1.0, 2.0))
                msg = encode(beacon)
                if radio.send(Packet(src.robot, dst.robot, len(msg), t)).delivered:
                    dst.receive_beacon(decode(msg, PeerBeacon))
            delta = src.make_delta(dst.robot, stamp=t, max_bytes=budget)
            if delta is None:
                continue
            msg = encode(delta)
            if radio.send(Packet(src.robot, dst.robot, len(msg), t)).delivered:
                src.mark_sent(dst.robot, delta)
                dst.receive_delta(decode(msg, MapDelta))


def team(names, positions, *, grid, relay, seed=0):
    robots = {n: MapExchange(robot=n, grid=grid, relay=relay) for n in names}
    for k, ex in enumerate(robots.values()):
        ex.publish_local(blob_map(grid, seed + k, share=0.3))
    model = make_link_model(CommConfig(model="disk_los", range_m=5.0))
    table = model.evaluate(t=0.0, names=names, positions=positions)
    radio = Radio(capacity_bytes_per_s=125_000.0, latency_s=0.01)
    radio.update(table)
    return robots, radio, table


def test_two_robots_converge_to_identical_team_maps():
    grid = GridSpec.for_world((12.0, 9.0))
    robots, radio, table = team(
        ["a", "b"], np.array([[0, 0, 0.3], [3, 0, 0.3]]), grid=grid, relay=False
    )
    a, b = robots["a"], robots["b"]
    assert a.team.digest() != b.team.digest()
    for k in range(6):
        exchange_round(robots, radio, table, t=k * 0.5, budget=4000)
        # Both keep exploring: new evidence flows as deltas
        if k == 2:
            a.publish_local(blob_map(grid, 10, share=0.5))
    assert a.team.digest() == b.team.digest()
    assert a.team.exact_digest() == b.team.exact_digest()
    assert a.team.entries() == b.team.entries()
    assert a.make_delta("b", stamp=9.0) is None and b.make_delta("a", stamp=9.0) is None
    assert b.peers["a"].goal == (1.0, 2.0)
    # The team map is the merge of both robots' published evidence, nothing else
    reference = TeamMap(grid)
    reference.apply(list(a.team.updates()))
    assert reference.exact_digest() == b.team.exact_digest()


def test_lost_deltas_are_sent_again_after_a_beacon():
    grid = GridSpec.for_world((8.0, 8.0))
    robots, radio, table = team(
        ["a", "b"], np.array([[0, 0, 0.3], [3, 0, 0.3]]), grid=grid, relay=False
    )
    a, b = robots["a"], robots["b"]
    lost = a.make_delta("b", stamp=0.0)
    a.mark_sent("b", lost)  # a believes it arrived; it did not
    assert a.make_delta("b", stamp=0.1) is None
    b.receive_delta(b.make_delta("a", stamp=0.1))  # own tiles echoed back are ignored
    a.receive_beacon(b.beacon(stamp=0.2, pose=(3.0, 0.0, 0.0)))
    again = a.make_delta("b", stamp=0.3)
    assert again is not None and len(again.data) == len(lost.data)
    b.receive_delta(again)
    assert "a" in b.team.sources


def test_links_down_means_no_exchange():
    grid = GridSpec.for_world((8.0, 8.0))
    robots, radio, table = team(
        ["a", "b"], np.array([[0, 0, 0.3], [7, 0, 0.3]]), grid=grid, relay=False
    )
    exchange_round(robots, radio, table, t=0.0)
    assert robots["a"].team.sources == ["a"] and robots["b"].team.sources == ["b"]
    assert radio.counters.dropped_packets["range"] == 4


@pytest.mark.parametrize("relay", [False, True])
def test_relay_carries_tiles_over_two_hops(relay):
    grid = GridSpec.for_world((10.0, 8.0))
    positions = np.array([[0, 0, 0.3], [4, 0, 0.3], [8, 0, 0.3]])  # a–b and b–c, not a–c
    robots, radio, table = team(["a", "b", "c"], positions, grid=grid, relay=relay)
    assert table.cause_of("a", "c") == "range"
    for k in range(4):
        exchange_round(robots, radio, table, t=k * 1.0)
    a, b, c = robots["a"], robots["b"], robots["c"]
    assert b.team.sources == ["a", "b", "c"]
    if relay:
        assert a.team.sources == c.team.sources == ["a", "b", "c"]
        assert a.team.digest() == b.team.digest() == c.team.digest()
        # Relayed tiles keep their source's version: nothing was re-versioned
        assert c.team.entries() == a.team.entries()
    else:
        assert a.team.sources == ["a", "b"] and c.team.sources == ["b", "c"]
        assert a.team.digest() != c.team.digest()


def test_grid_mismatch_and_bad_payloads_are_rejected():
    ex = MapExchange(robot="a", grid=SMALL)
    other = MapExchange(robot="b", grid=GridSpec(shape=(60, 70), tile_cells=16, quant_step=0.1))
    other.publish_local(np.ones((60, 70), dtype=np.float32))
    assert ex.receive_delta(other.make_delta("a", stamp=0.0)) == 0
    assert ex.rejected["grid"] == 1
    beacon = PeerBeacon(
        robot="c",
        stamp=0.0,
        pose=[0, 0],
        goal=None,
        prev_goal=None,
        grid_id=SMALL.grid_id,
        have_sources=[],
        have=zlib.compress(b""),
    )
    assert ex.receive_beacon(beacon) is None and ex.rejected["malformed"] == 1


def test_full_delta_of_a_60m_map_fits_a_1mbit_link_in_one_second():
    grid = GridSpec.for_world((60.0, 60.0))
    assert grid.shape == (600, 600) and grid.n_tiles == 19 * 19
    ex = MapExchange(robot="a", grid=grid)
    local = blob_map(grid, 42, share=0.2)
    ex.publish_local(local)
    delta = ex.make_delta("b", stamp=0.0)
    wire = len(encode(delta))
    # For comparison: the same tiles as zlib float16
    f16 = sum(
        len(
            zlib.compress(
                np.ascontiguousarray(
                    local[grid.tile_slices(t)[0], grid.tile_slices(t)[1]].astype(np.float16)
                ).tobytes(),
                6,
            )
        )
        for t in delta.tiles
    )
    raw = 600 * 600 * 4
    print(
        f"\n60x60 m map, {np.mean(local != 0):.0%} known, {len(delta.data)} of "
        f"{grid.n_tiles} tiles: int8+zlib delta {wire} B on the wire "
        f"({wire / 125_000:.2f} s at 1 Mbit/s); float16+zlib tiles {f16} B; raw float32 {raw} B"
    )
    assert wire < 125_000
    # And it is lossless up to the quantization step
    received = TeamMap(grid)
    received.apply(decode(encode(delta), MapDelta).updates())
    assert np.max(np.abs(received.logodds() - local)) <= grid.quant_step / 2 + 1e-6
