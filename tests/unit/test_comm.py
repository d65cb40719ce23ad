"""Link models, scenario events and radio shaping on hand-made geometry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usar_swarm.base.comm import (
    CAUSES,
    Effects,
    LinkTable,
    OpenLink,
    Packet,
    Radio,
    Scenario,
    effects_at,
    load_scenario,
    make_link_model,
    occlusion_matrix,
)
from usar_swarm.base.comm.links import INJECTED, LOSS, OK, PathLoss
from usar_swarm.base.comm.radio import Delivery
from usar_swarm.base.comm.scenario import ramp_loss
from usar_swarm.base.config import ConfigError
from usar_swarm.base.config.models import CommConfig, ScenarioConfig, ScenarioEvent, Zone

H = 0.3  # antenna height


def line(*xs: float) -> np.ndarray:
    return np.array([[x, 0.0, H] for x in xs])


def table(model, positions, *, t=0.0, occ=None, effects=None, names=None):
    names = names or [f"r{i}" for i in range(len(positions))]
    return model.evaluate(t=t, names=names, positions=positions, occlusions=occ, effects=effects)


# --------------------------------------------------------------------------- disk_los


def test_disk_range_edge_is_inclusive():
    model = make_link_model(CommConfig(model="disk_los", range_m=5.0))
    tab = table(model, line(0.0, 5.0, 10.000001))
    assert tab.cause_of("r0", "r1") == "ok" and tab.cause_of("r1", "r0") == "ok"
    assert tab.cause_of("r1", "r2") == "range"
    assert tab.cause_of("r0", "r2") == "range"
    assert tab.neighbours("r1") == ["r0"]
    assert not tab.up.diagonal().any()


def test_disk_occlusion_blocks_and_range_takes_precedence():
    model = make_link_model(CommConfig(model="disk_los"))
    positions = line(0.0, 3.0, 9.0)
    occ = occlusion_matrix(3, np.array([[0, 1], [0, 2]]), np.array([1, 2]))
    tab = table(model, positions, occ=occ)
    assert tab.cause_of("r0", "r1") == "occlusion"
    assert tab.cause_of("r1", "r0") == "occlusion"
    assert tab.cause_of("r0", "r2") == "range"
    assert tab.cause_of("r1", "r2") == "range"  # 6 m
    assert tab.counts() == {"ok": 0, "range": 4, "occlusion": 2, "loss": 0, "injected": 0}


def test_connected_links_are_up_through_walls_and_at_any_distance():
    model = make_link_model(CommConfig(model="connected", range_m=5.0))
    positions = line(0.0, 3.0, 900.0)
    occ = occlusion_matrix(3, np.array([[0, 1], [0, 2]]), np.array([4, 9]))
    tab = table(model, positions, occ=occ)
    assert tab.counts() == {"ok": 6, "range": 0, "occlusion": 0, "loss": 0, "injected": 0}
    assert tab.neighbours("r2") == ["r0", "r1"] and not tab.up.diagonal().any()


def test_candidate_pairs_are_the_pairs_in_range():
    model = make_link_model(CommConfig(model="disk_los", range_m=5.0))
    pairs = model.candidate_pairs(line(0.0, 5.0, 10.5, 14.0))
    assert pairs.tolist() == [[0, 1], [2, 3]]


def test_link_table_up_cannot_disagree_with_cause():
    cause = np.array([[OK, LOSS], [OK, OK]])
    tab = LinkTable(names=("a", "b"), cause=cause, stamp=1.0)
    assert tab.up.tolist() == [[False, False], [True, False]]
    with pytest.raises(ValueError):
        tab.cause[0, 1] = OK  # read-only once checked


# --------------------------------------------------------------------------- made_net


def test_made_net_failure_blocks_exactly_dropout_steps():
    config = CommConfig(model="made_net")
    config.made_net.success_prob = 0.0
    config.made_net.dropout_steps = 7
    model = make_link_model(config, seed=3)
    positions = line(0.0, 2.0)
    first = table(model, positions, t=0.0)
    assert first.cause_of("r0", "r1") == "loss"
    # From now on every exchange would succeed: only the block keeps the link down
    model.config.made_net.success_prob = 1.0
    states = [table(model, positions, t=0.1 * k).cause_of("r0", "r1") for k in range(1, 12)]
    assert states == ["loss"] * 7 + ["ok"] * 4


def test_made_net_block_runs_down_while_out_of_range():
    config = CommConfig(model="made_net")
    config.made_net.success_prob = 0.0
    model = make_link_model(config, seed=0)
    table(model, line(0.0, 2.0))
    model.config.made_net.success_prob = 1.0
    far = [table(model, line(0.0, 9.0)).cause_of("r0", "r1") for _ in range(7)]
    assert far == ["range"] * 7
    assert table(model, line(0.0, 2.0)).cause_of("r0", "r1") == "ok"


def test_made_net_down_runs_are_whole_blocks_and_symmetric():
    config = CommConfig(model="made_net")
    config.made_net.success_prob = 0.6
    model = make_link_model(config, seed=11)
    positions = line(0.0, 1.0, 2.0)
    downs = []
    for k in range(300):
        tab = table(model, positions, t=0.1 * k)
        assert np.array_equal(tab.up, tab.up.T)
        downs.append(not tab.up[0, 1])
    runs, run = [], 0
    for down in downs + [False]:
        if down:
            run += 1
        elif run:
            runs.append(run)
            run = 0
    runs = runs[:-1] if downs[-1] else runs  # the last run may be cut by the end
    assert runs and all(r % 8 == 0 for r in runs)
    assert 8 in runs


def test_made_net_is_seeded():
    config = CommConfig(model="made_net")
    positions = line(0.0, 1.0, 2.0, 3.0)

    def run(seed):
        model = make_link_model(config, seed=seed)
        return np.stack([table(model, positions, t=0.1 * k).cause for k in range(60)])

    assert np.array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


# --------------------------------------------------------------------------- path_loss


def path_loss_config(std: float) -> CommConfig:
    config = CommConfig(model="path_loss")
    config.path_loss.shadowing_std_db = std
    return config


def test_path_loss_is_monotone_in_distance_and_occlusions():
    model = make_link_model(path_loss_config(0.0))
    ds = np.linspace(0.5, 200.0, 400)
    up = np.zeros((4, len(ds)), dtype=bool)
    rssi = np.zeros((4, len(ds)))
    for k in range(4):
        for m, d in enumerate(ds):
            tab = table(model, line(0.0, d), occ=np.array([[0, k], [k, 0]]))
            up[k, m], rssi[k, m] = tab.up[0, 1], tab.rssi_dbm[0, 1]
    assert np.all(np.diff(rssi, axis=1) <= 0) and np.all(np.diff(rssi, axis=0) < 0)
    # Up is a prefix in distance and shrinks with every obstacle
    for k in range(4):
        assert np.all(np.diff(up[k].astype(int)) <= 0)
    assert np.all(up[1:] <= up[:-1])
    assert up[0].sum() > up[1].sum() > up[2].sum() > up[3].sum() > 0
    # The threshold sits where the budget says
    pl = model.config.path_loss
    limit = 10 ** ((pl.tx_power_dbm - pl.rx_threshold_dbm - pl.ref_loss_db) / (10 * pl.exponent))
    assert np.array_equal(up[0], ds <= limit)


def test_path_loss_causes():
    model = make_link_model(path_loss_config(0.0))
    far = table(model, line(0.0, 500.0))
    assert far.cause_of("r0", "r1") == "range"
    walls = table(model, line(0.0, 10.0), occ=np.array([[0, 5], [5, 0]]))
    assert walls.cause_of("r0", "r1") == "occlusion"


def test_path_loss_shadowing_is_seeded_and_bounded_by_reach():
    config = path_loss_config(4.0)
    config.path_loss.tx_power_dbm = 0.0  # free-space reach 25 m, 110 m with +4σ shadowing
    config.path_loss.obstacle_loss_db = 30.0
    rng = np.random.default_rng(0)
    positions = np.vstack([rng.uniform(-12, 12, size=(6, 3)), [[300, 0, H], [-300, 50, H]]])
    occ = (rng.random((8, 8)) < 0.2).astype(int)

    def run(seed, tau):
        model = PathLoss(config, seed=seed, shadowing_tau_s=tau)
        tabs = [table(model, positions, t=0.1 * k, occ=occ) for k in range(30)]
        return model, np.stack([t.cause for t in tabs]), np.stack([t.rssi_dbm for t in tabs])

    model, causes, rssi = run(1, 1.0)
    _, causes_again, _ = run(1, 1.0)
    _, causes_other, _ = run(2, 1.0)
    assert np.array_equal(causes, causes_again)
    assert not np.array_equal(causes, causes_other)
    # Some links flicker with shadowing; none beyond the reach is ever up
    assert ((causes == LOSS).any(axis=0) & (causes == OK).any(axis=0)).any()
    beyond = table(model, positions).distance_m > model.reach_m
    assert not (causes == OK)[:, beyond].any()
    # Correlated shadowing changes less from one evaluation to the next than redrawn shadowing
    _, _, redrawn = run(1, 0.0)
    near = ~beyond & ~np.eye(8, dtype=bool)
    step = np.abs(np.diff(rssi, axis=0))[:, near].mean()
    assert step < 0.6 * np.abs(np.diff(redrawn, axis=0))[:, near].mean()


def test_asymmetric_links_when_asked():
    config = path_loss_config(6.0)
    model = make_link_model(config, seed=4, symmetric=False)
    positions = np.random.default_rng(1).uniform(-150, 150, size=(6, 3))
    tab = table(model, positions)
    assert not np.allclose(tab.rssi_dbm, tab.rssi_dbm.T)


def test_unknown_model_is_named():
    config = CommConfig()
    object.__setattr__(config, "model", "bogus")
    with pytest.raises(
        ValueError, match="unknown link model 'bogus' \\(known: connected, disk_los"
    ):
        make_link_model(config)


# --------------------------------------------------------------------------- scenarios


NAMES = ["a", "b", "c", "d"]
TEAM = line(0.0, 1.0, 2.0, 3.0)


def causes_at(events, t, positions=TEAM, seed=0):
    model = make_link_model(CommConfig(model="disk_los"), seed=seed)
    return table(model, positions, t=t, effects=effects_at(events, t), names=NAMES)


def test_partition_exactly_during_its_window():
    events = [
        ScenarioEvent(kind="partition", t_start_s=10.0, t_end_s=20.0, groups=[["a", "b"], ["c"]])
    ]
    for t in (0.0, 9.999, 20.0, 35.0):
        assert causes_at(events, t).up.sum() == 12
    for t in (10.0, 15.0, 19.999):
        tab = causes_at(events, t)
        assert tab.cause_of("a", "b") == "ok"
        assert tab.cause_of("a", "c") == "injected" and tab.cause_of("c", "b") == "injected"
        # d is in no group: it is in the implicit rest group, cut off from both
        assert tab.cause_of("d", "a") == "injected" and tab.cause_of("c", "d") == "injected"


def test_jam_zones_silence_robots_inside():
    circle = Zone(shape="circle", center=(1.0, 0.0), radius_m=0.5)
    events = [ScenarioEvent(kind="jam", t_start_s=0.0, zone=circle)]
    tab = causes_at(events, 1.0)
    assert tab.neighbours("b") == []
    assert tab.cause_of("c", "b") == "injected"
    assert tab.neighbours("a") == ["c", "d"]
    rect = Zone(shape="rect", min_xy=(1.5, -1.0), max_xy=(3.0, 1.0))
    tab = causes_at([ScenarioEvent(kind="jam", t_start_s=0.0, zone=rect)], 1.0)
    assert tab.neighbours("a") == ["b"] and tab.neighbours("d") == []


def test_blackout_and_radio_down():
    blackout = [ScenarioEvent(kind="blackout", t_start_s=5.0, t_end_s=6.0)]
    assert causes_at(blackout, 5.5).counts()["injected"] == 12
    assert causes_at(blackout, 6.0).counts()["ok"] == 12
    down = [ScenarioEvent(kind="radio_down", t_start_s=0.0, robots=["c"])]
    tab = causes_at(down, 1.0)
    assert tab.neighbours("c") == [] and tab.cause_of("a", "c") == "injected"
    assert tab.counts()["ok"] == 6


def test_physical_causes_win_over_injected():
    blackout = [ScenarioEvent(kind="blackout", t_start_s=0.0)]
    tab = causes_at(blackout, 1.0, positions=line(0.0, 1.0, 2.0, 30.0))
    assert tab.cause_of("a", "d") == "range" and tab.cause_of("a", "b") == "injected"


def test_loss_ramp():
    ramp = ScenarioEvent(kind="loss_ramp", t_start_s=10.0, t_end_s=20.0, loss_from=0.2, loss_to=0.6)
    assert ramp_loss(ramp, 10.0) == pytest.approx(0.2)
    assert ramp_loss(ramp, 15.0) == pytest.approx(0.4)
    assert ramp_loss(ramp, 20.0) == pytest.approx(0.6)
    assert effects_at([ramp], 9.9).extra_loss == 0.0
    assert effects_at([ramp, ramp], 15.0).extra_loss == pytest.approx(1 - 0.6**2)
    # Realized loss follows the ramp
    model = make_link_model(CommConfig(model="disk_los"), seed=2)
    shares = []
    for t in (11.0, 19.0):
        tabs = [
            table(model, TEAM, t=t, effects=effects_at([ramp], t), names=NAMES) for _ in range(150)
        ]
        shares.append(np.mean([tb.counts()["injected"] / 12 for tb in tabs]))
        assert all(np.array_equal(tb.up, tb.up.T) for tb in tabs)
    assert shares[0] == pytest.approx(ramp_loss(ramp, 11.0), abs=0.05)
    assert shares[1] == pytest.approx(ramp_loss(ramp, 19.0), abs=0.05)


def test_effects_without_events_are_inactive():
    assert not effects_at([], 3.0).active
    assert not Effects().blocked(NAMES, TEAM).any()


def test_scenario_file_loads(tmp_path):
    path = tmp_path / "storm.yaml"
    path.write_text(
        "events:\n"
        "  - {kind: blackout, t_start_s: 5, t_end_s: 8}\n"
        "  - kind: jam\n"
        "    t_start_s: 1\n"
        "    zone: {shape: circle, center: [0, 0], radius_m: 2}\n"
    )
    events = load_scenario(path, robots=NAMES)
    assert [e.kind for e in events] == ["blackout", "jam"]
    assert effects_at(events, 6.0).blackout and not effects_at(events, 8.0).blackout


def test_scenario_file_errors_name_file_and_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("events:\n  - {kind: blackout, t_strat_s: 5}\n")
    with pytest.raises(
        ConfigError,
        match=r"bad\.yaml: events\.0\.t_strat_s: unknown key "
        r"\(did you mean 't_start_s'\?\)",
    ):
        load_scenario(path)
    path.write_text("events:\n  - {kind: blackout, t_start_s: 1}\n  - {kind: jam, t_start_s: 2}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: events\.1\.zone: a jam event needs a zone"):
        load_scenario(path)
    path.write_text("events:\n  - {kind: radio_down, t_start_s: 1, robots: [zz]}\n")
    with pytest.raises(ConfigError, match=r"events\.0\.robots: unknown robot 'zz'"):
        load_scenario(path, robots=NAMES)
    path.write_text("events: [{kind: loss_ramp, t_start_s: 3}]\n")
    with pytest.raises(ConfigError, match=r"events\.0\.t_end_s: a loss_ramp needs an end time"):
        load_scenario(path)


def test_config_scenario_and_runtime_injection(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("events: [{kind: radio_down, t_start_s: 0, robots: [a]}]\n")
    config = ScenarioConfig(file=path, events=[ScenarioEvent(kind="blackout", t_start_s=50)])
    from usar_swarm.base.comm import scenario_events

    scenario = Scenario(scenario_events(config, robots=NAMES), robots=NAMES)
    assert [e.kind for e in scenario.events] == ["radio_down", "blackout"]
    scenario.inject(ScenarioEvent(kind="partition", t_start_s=10, groups=[["a"], ["b"]]))
    assert scenario.effects_at(12.0).partitions and not scenario.effects_at(9.0).partitions
    with pytest.raises(ConfigError, match=r"<injected>: event\.0\.zone: a jam event needs"):
        scenario.inject(ScenarioEvent(kind="jam", t_start_s=1))


# --------------------------------------------------------------------------- radio


@st.composite
def tables_and_packets(draw):
    n = draw(st.integers(2, 5))
    names = [f"r{i}" for i in range(n)]
    cause = np.array(
        draw(st.lists(st.sampled_from(range(len(CAUSES))), min_size=n * n, max_size=n * n))
    ).reshape(n, n)
    pairs = st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(lambda p: p[0] != p[1])
    packets = draw(
        st.lists(st.tuples(pairs, st.integers(1, 3000), st.floats(0, 0.2)), min_size=1, max_size=40)
    )
    return LinkTable(names=tuple(names), cause=cause, stamp=0.0), packets


@settings(max_examples=150, deadline=None)
@given(tables_and_packets())
def test_radio_never_delivers_over_a_down_link(case):
    tab, packets = case
    radio = Radio(capacity_bytes_per_s=20_000.0, latency_s=0.01)
    radio.update(tab)
    t = 0.0
    for (i, j), size, dt in packets:
        t += dt
        d = radio.send(Packet(tab.names[i], tab.names[j], size, t))
        if d.delivered:
            assert tab.up[i, j]
            assert d.deliver_time >= t + 0.01
        elif not tab.up[i, j]:
            assert d.cause == CAUSES[tab.cause[i, j]]
        else:
            assert d.cause == "capacity"
    c = radio.counters
    assert c.delivered_packets + sum(c.dropped_packets.values()) == c.sent_packets == len(packets)
    assert c.delivered_bytes + sum(c.dropped_bytes.values()) == c.sent_bytes


def test_delivery_needs_an_open_link_for_its_own_packet():
    packet = Packet("a", "b", 10, 0.0)
    with pytest.raises(ValueError):
        Delivery(packet, "ok", 0.1, link=None)
    with pytest.raises(TypeError):
        OpenLink(object(), "a", "b", 0.0)
    tab = LinkTable(names=("a", "b", "c"), cause=np.zeros((3, 3), dtype=int), stamp=0.0)
    with pytest.raises(ValueError, match="not this packet's link"):
        Delivery(packet, "ok", 0.1, link=tab.open_link("a", "c"))
    down = LinkTable(names=("a", "b"), cause=np.array([[0, INJECTED], [0, 0]]), stamp=0.0)
    assert down.open_link("a", "b") is None and down.open_link("b", "a") is not None


def test_radio_capacity_latency_and_counters():
    radio = Radio(capacity_bytes_per_s=1000.0, latency_s=0.05, burst_s=1.0)
    assert radio.send(Packet("a", "b", 10, 0.0)).cause == "unknown"  # no table yet
    radio.update(LinkTable(names=("a", "b"), cause=np.zeros((2, 2), dtype=int), stamp=0.0))
    sent = [radio.send(Packet("a", "b", 200, 1.0)) for _ in range(7)]
    assert [d.delivered for d in sent] == [True] * 5 + [False] * 2
    assert sent[0].deliver_time == pytest.approx(1.0 + 0.05 + 0.2)
    assert all(d.cause == "capacity" for d in sent[5:])
    # Half a second refills 500 bytes: two more packets, then full again
    later = [radio.send(Packet("a", "b", 200, 1.5)).delivered for _ in range(3)]
    assert later == [True, True, False]
    # The reverse link has its own bucket
    assert radio.send(Packet("b", "a", 1000, 1.5)).delivered
    assert not radio.send(Packet("b", "a", 1001, 10.0)).delivered  # larger than the bucket
    c = radio.counters.as_dict()
    assert c["delivered_packets"] == 8 and c["delivered_bytes"] == 7 * 200 + 1000
    assert c["dropped_packets"] == {
        "range": 0,
        "occlusion": 0,
        "loss": 0,
        "capacity": 4,
        "injected": 0,
        "unknown": 1,
    }


# --------------------------------------------------------------------------- scenario counts


def test_a_scenarios_own_drop_count_is_the_packets_it_stopped():
    """A partition {a} | rest over a team where c is out of everyone's range: the table gives
    a->c cause 'range' (physics first), yet the scenario stopped it too. Per cause the drops
    add up to the drops; the scenario's own count is every packet across the partition."""
    positions = line(0.0, 1.0, 30.0, 2.0)  # a, b, c (far off), d
    events = [ScenarioEvent(kind="partition", t_start_s=0.0, t_end_s=5.0, groups=[["a"]])]
    model = make_link_model(CommConfig(model="disk_los"), seed=0)
    radio = Radio(capacity_bytes_per_s=1e9, latency_s=0.0)
    rounds, sent = 10, 0
    for k in range(rounds):
        t = 0.1 * k
        tab = table(model, positions, t=t, effects=effects_at(events, t), names=NAMES)
        assert tab.cause_of("a", "c") == "range" and tab.injected_on("a", "c")
        assert tab.cause_of("a", "b") == "injected" and not tab.injected_on("b", "d")
        radio.update(tab)
        for src in NAMES:
            for dst in NAMES:
                if src != dst:
                    radio.send(Packet(src, dst, 100, t))
                    sent += 1
    counters = radio.counters
    across = 6  # a<->b, a<->c, a<->d
    assert counters.scenario_dropped_packets == across * rounds
    assert counters.scenario_dropped_bytes == across * rounds * 100
    assert counters.dropped_packets["injected"] == 4 * rounds  # a<->b, a<->d
    assert counters.dropped_packets["range"] == 6 * rounds  # every link to or from c
    assert counters.delivered_packets + sum(counters.dropped_packets.values()) == sent
    # After the event the mask is gone and nothing more counts as the scenario's
    tab = table(model, positions, t=6.0, effects=effects_at(events, 6.0), names=NAMES)
    assert tab.injected is None and not tab.injected_on("a", "b")


def test_a_table_cannot_say_injected_without_the_mask():
    cause = np.array([[OK, INJECTED], [INJECTED, OK]], dtype=np.int8)
    with pytest.raises(ValueError, match="missing from the injected mask"):
        LinkTable(names=("a", "b"), cause=cause, stamp=0.0, injected=np.zeros((2, 2), bool))
    tab = LinkTable(names=("a", "b"), cause=cause, stamp=0.0, injected=np.ones((2, 2), bool))
    assert tab.injected_on("a", "b") and not tab.injected[0, 0]
