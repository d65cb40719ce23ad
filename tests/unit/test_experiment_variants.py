"""Experiment variants (named override sets crossed with the matrix) and the team figures of
the report: the comm-matters matrix and the seed matrix on the seed profile, without
processes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from usar_swarm.apps.experiment import expand, load_experiment, select_any
from usar_swarm.apps.experiment.report import cells, write_report
from usar_swarm.apps.experiment.results import (
    COLUMNS,
    append_result,
    read_results,
    result_row,
    team_figures,
)
from usar_swarm.apps.experiment.trials import trial_config
from usar_swarm.base.config.loader import ConfigError

REPO = Path(__file__).resolve().parents[2]
EXPERIMENTS = REPO / "configs" / "experiments"


def test_comm_matters_is_three_worlds_by_four_radios_by_three_seeds(tmp_path: Path) -> None:
    exp = load_experiment(EXPERIMENTS / "comm_matters.yaml")
    trials = expand(exp)
    assert len(trials) == 36
    assert [t.variant for t in trials[::9]] == ["connected", "los5", "made_net50", "blackout"]
    assert {t.world for t in trials} == {"building", "rubble", "scatter"}
    assert {t.robots for t in trials} == {3} and {t.profile for t in trials} == {"seed"}
    assert sorted({t.seed for t in trials}) == [1, 2, 3]
    assert len({t.id for t in trials}) == 36
    # Each radio runs the same (world, start, seed) triples
    triples = {v: {(t.world, t.start, t.seed) for t in trials if t.variant == v} for v in
               ("connected", "blackout")}  # fmt: skip
    assert triples["connected"] == triples["blackout"]
    # The variant's overrides reach the run config, over the experiment's and the profile's
    by_variant = {t.variant: t for t in trials if t.world == "building" and t.seed == 1}
    run = tmp_path / "run"
    connected = trial_config(exp, by_variant["connected"], run_dir=run)
    lossy = trial_config(exp, by_variant["made_net50"], run_dir=run)
    dark = trial_config(exp, by_variant["blackout"], run_dir=run)
    assert connected.comm.model == "connected" and connected.scenario.events == []
    assert (lossy.comm.model, lossy.comm.range_m, lossy.comm.made_net.success_prob) == (
        "made_net", 5.0, 0.5,
    )  # fmt: skip
    assert [(e.kind, e.t_start_s, e.t_end_s) for e in dark.scenario.events] == [
        ("blackout", 0.0, None)
    ]
    assert dark.agent.mapping.sources == ["camera"] and dark.world.kind == "building"
    # --only picks a variant
    picked = select_any(trials, ["world=scatter,variant=blackout"])
    assert [t.id for t in picked] == [
        "seed-blackout-wscatter-r3-bottom_left-s1",
        "seed-blackout-wscatter-r3-top_right-s2",
        "seed-blackout-wscatter-r3-middle-s3",
    ]


def test_seed_profile_matrix_is_the_seed_matrix_on_the_seed_profile() -> None:
    plain = expand(load_experiment(EXPERIMENTS / "seed_table4.yaml"))
    trials = expand(load_experiment(EXPERIMENTS / "seed_table4_seed_profile.yaml"))
    assert len(trials) == 60 and {t.profile for t in trials} == {"seed"}
    training = [t for t in plain if t.profile == "training"]
    assert [(t.world, t.robots, t.start, t.seed) for t in trials] == [
        (t.world, t.robots, t.start, t.seed) for t in training
    ]
    assert trials[0].id == "seed-w20-r2-bottom_left-s1"  # no variant, no tag


def test_a_bad_variant_name_is_an_error_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / "w.yaml").write_text(yaml.safe_dump({"world": {"size_m": [12, 12]}}))
    path = tmp_path / "exp.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "x",
                "worlds": {12: {"config": "w.yaml", "time_limit_s": 10}},
                "robots": [2],
                "starts": ["middle"],
                "variants": {"5 m": {"comm.range_m": 5.0}},
            }
        )
    )
    with pytest.raises(ConfigError, match=r"exp\.yaml: variants: .*variant name '5 m'"):
        load_experiment(path)


def _summary(time_s: float | None, *, distances, goals, unique, coverage) -> dict:
    return {
        "exploration_time_s": time_s,
        "coverage": coverage,
        "stop_reason": "coverage reached",
        "robots": {
            f"r{i + 1}": {
                "distance_m": d,
                "collisions": 0,
                "unique_share": u,
                "agent": {"explore": {"goals_issued": g}},
            }
            for i, (d, g, u) in enumerate(zip(distances, goals, unique, strict=True))
        },
    }


def _rows(trials: list, tmp_path: Path, time_of) -> list[dict]:
    """A result row per trial: ``time_of(trial)`` s, each robot 10 m and 2 goals, 30 % unique."""
    return [
        result_row(
            t,
            _summary(
                time_of(t), distances=[10.0] * 3, goals=[2] * 3, unique=[0.3] * 3, coverage=0.96
            ),
            run_dir=tmp_path / t.id,
        )
        for t in trials
    ]


def test_team_figures_from_a_summary() -> None:
    summary = _summary(
        100.0, distances=[10.0, 20.0, 30.5], goals=[3, 4, 8], unique=[0.2, 0.3, 0.1], coverage=0.8
    )
    figures = team_figures(summary)
    # (0.8 - 0.6) / 0.8 of the explored area was mapped by two or more robots
    assert figures == {"distance_m": 60.5, "goals_per_robot": 5.0, "explored_twice": 0.25}
    del summary["robots"]["r2"]["agent"]
    assert team_figures(summary)["goals_per_robot"] == ""


def test_report_puts_each_radio_over_the_connected_one(tmp_path: Path) -> None:
    exp = load_experiment(EXPERIMENTS / "comm_matters.yaml")
    trials = [t for t in expand(exp) if t.world == "scatter"]
    times = {"connected": 100.0, "los5": 150.0, "made_net50": 180.0, "blackout": 250.0}
    rows = _rows(trials, tmp_path, lambda t: times[t.variant] + t.seed)
    table = cells(trials, rows, reference={})
    assert [c.profile for c in table] == [
        "seed/connected", "seed/los5", "seed/made_net50", "seed/blackout",
    ]  # fmt: skip
    assert [c.mean_time_s for c in table] == [102.0, 152.0, 182.0, 252.0]
    text = write_report(
        tmp_path, title="comm", trials=trials, rows=rows, curves={}, sessions=[], reference={}
    )
    assert "| `seed/blackout` | scatter | 3 | 252.0 | 30.0 | 2.0 | 6.2% | 2.47x |" in text
    assert "| `seed/connected` | scatter | 3 | 102.0 | 30.0 | 2.0 | 6.2% | 1.00x |" in text
    assert (tmp_path / "variants.png").is_file() and (tmp_path / "figure21.png").is_file()


def test_results_written_before_the_team_columns_take_them_on(tmp_path: Path) -> None:
    old = COLUMNS[: COLUMNS.index("variant")]
    path = tmp_path / "results.csv"
    values = {"trial_id": "a", "robots": "2", "seed": "1", "reached": "True"}
    path.write_text(",".join(old) + "\n" + ",".join(values.get(c, "") for c in old) + "\n")
    exp = load_experiment(EXPERIMENTS / "comm_matters.yaml")
    trial = expand(exp)[0]
    summary = _summary(90.0, distances=[1.0] * 3, goals=[1] * 3, unique=[0.3] * 3, coverage=1.0)
    append_result(tmp_path, result_row(trial, summary, run_dir=tmp_path))
    assert path.read_text().splitlines()[0] == ",".join(COLUMNS)
    rows = {r["trial_id"]: r for r in read_results(tmp_path)}
    assert rows["a"]["variant"] == "" and rows["a"]["distance_m"] is None
    assert rows[trial.id]["variant"] == "connected" and rows[trial.id]["distance_m"] == 3.0


def test_milestones_split_the_bulk_of_the_exploration_from_its_tail(tmp_path: Path) -> None:
    """Connected covers 80 % in half blackout's time but finishes later: the milestones show
    both, each radio's over connected's."""
    exp = load_experiment(EXPERIMENTS / "comm_matters.yaml")
    trials = [
        t for t in expand(exp) if t.world == "building" and t.variant in ("connected", "blackout")
    ]
    # Coverage climbs linearly to 0.9 at ``bulk`` s, then to 0.96 at ``end`` s
    shape = {"connected": (100.0, 400.0), "blackout": (200.0, 300.0)}

    def curve(bulk: float, end: float) -> np.ndarray:
        t = np.arange(0.0, end + 1.0)
        cov = np.where(t <= bulk, 0.9 * t / bulk, 0.9 + 0.06 * (t - bulk) / (end - bulk))
        return np.column_stack([t, cov])

    curves = {t: curve(*shape[t.variant]) for t in trials}
    # One blackout trial stops short of 90 %: its level is marked, the mean is over the others
    short = next(t for t in trials if t.variant == "blackout")
    curves[short] = curves[short][curves[short][:, 1] < 0.85]
    rows = _rows(trials, tmp_path, lambda t: shape[t.variant][1] * 0.95 / 0.96)
    table = cells(trials, rows, reference={}, curves=curves)
    connected, blackout = table
    assert connected.milestones_s == (56.0, 89.0, 100.0)
    assert blackout.milestones_reached == (3, 3, 2) and blackout.curves == 3
    text = write_report(
        tmp_path, title="comm", trials=trials, rows=rows, curves=curves, sessions=[], reference={}
    )
    assert "| table | world | robots | 50% | 80% | 90% | 95% |" in text
    assert (
        "| `seed/connected` | building | 3 | 56.0 (1.00x) | 89.0 (1.00x) | 100.0 (1.00x) |" in text
    )
    assert (
        "| `seed/blackout` | building | 3 | 112.0 (2.00x) | 178.0 (2.00x) | 200.0 ! (2.00x) |"
        in text
    )
    # No curves, no milestones
    assert "Coverage milestones" not in write_report(
        tmp_path, title="comm", trials=trials, rows=rows, curves={}, sessions=[], reference={}
    )
