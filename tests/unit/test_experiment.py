"""Experiment machinery without processes: config, expansion, resume plan, ETA, report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from usar_swarm.apps.experiment import expand, load_experiment, parse_filter, select, select_any
from usar_swarm.apps.experiment.eta import Running, expected_sim_s, remaining_wall_s
from usar_swarm.apps.experiment.report import (
    baseline_comparisons,
    cells,
    code_summary,
    falls_with_team_size,
    profile_comparisons,
    write_report,
)
from usar_swarm.apps.experiment.results import (
    append_result,
    clear_trial_dir,
    plan,
    read_results,
    result_row,
    trial_dir,
)
from usar_swarm.apps.experiment.runner import check_configs
from usar_swarm.base.config.loader import ConfigError

REPO = Path(__file__).resolve().parents[2]
SEED = REPO / "configs" / "experiments" / "seed_table4.yaml"
MADE_NET = REPO / "configs" / "experiments" / "seed_table4_made_net.yaml"


def _write(tmp: Path, data: dict, name: str = "exp.yaml") -> Path:
    path = tmp / name
    path.write_text(yaml.safe_dump(data))
    return path


def _tiny(tmp: Path, **extra) -> dict:
    world = tmp / "world.yaml"
    world.write_text(yaml.safe_dump({"world": {"size_m": [12, 12]}}))
    return {
        "name": "tiny",
        "worlds": {12: {"config": "world.yaml", "time_limit_s": 30}},
        "robots": [2, 3],
        "starts": ["bottom_left", "middle"],
        "output": str(tmp / "out"),
        **extra,
    }


# --------------------------------------------------------------------------- expansion


def test_seed_matrix_is_60_training_trials_plus_30_on_full() -> None:
    trials = expand(load_experiment(SEED))
    by_profile = {p: [t for t in trials if t.profile == p] for p in ("training", "full")}
    assert len(trials) == 90
    assert len(by_profile["training"]) == 60 and len(by_profile["full"]) == 30
    assert {t.world for t in by_profile["full"]} == {"20", "30"}
    assert {(t.world, t.robots) for t in by_profile["training"]} == {
        (w, n) for w in ("20", "30", "40", "60") for n in range(2, 7)
    }
    assert len({t.id for t in trials}) == 90  # folders never collide
    assert {t.seed for t in trials} == {1}  # same_world: one map per world size


def test_made_net_variant_extends_the_matrix_with_comm_loss(tmp_path: Path) -> None:
    base, lossy = load_experiment(SEED), load_experiment(MADE_NET)
    # the seed's 60 trials: the parent's full-profile rows are removed by `full: null`
    assert [t.id for t in expand(lossy)] == [t.id for t in expand(base) if t.profile == "training"]
    assert lossy.baseline == SEED.resolve()
    assert lossy.out_dir != base.out_dir
    assert lossy.overrides["comm.made_net.success_prob"] == 0.5
    assert lossy.reference == base.reference
    from usar_swarm.apps.experiment.trials import trial_config

    trial = expand(lossy)[0]
    cfg = trial_config(lossy, trial, run_dir=tmp_path / "t")
    assert cfg.comm.model == "made_net" and cfg.comm.made_net.success_prob == 0.5
    assert cfg.comm.range_m == 5.0 and cfg.run.mode == "lockstep"
    assert cfg.robots.count == trial.robots and cfg.robots.start == trial.start
    assert cfg.run.duration_s == trial.time_limit_s and cfg.run.until_coverage == 0.95
    # the training profile is laid over the world file
    assert cfg.sensors.lidar.horizontal_resolution == 450


def test_seed_rules_and_filters(tmp_path: Path) -> None:
    exp = load_experiment(_write(tmp_path, _tiny(tmp_path, seed={"base": 5, "rule": "per_trial"})))
    trials = expand(exp)
    assert [t.seed for t in trials] == [5, 6, 7, 8]
    exp = load_experiment(_write(tmp_path, _tiny(tmp_path, seed={"base": 5, "rule": "per_start"})))
    assert [t.seed for t in expand(exp)] == [5, 6, 5, 6]

    seed_trials = expand(load_experiment(SEED))
    assert len(select(seed_trials, parse_filter("world=20,robots=3"))) == 6
    chosen = select(seed_trials, parse_filter("world=20,robots=3,profile=training"))
    assert sorted(t.start for t in chosen) == ["bottom_left", "middle", "top_right"]
    assert len(select(seed_trials, parse_filter("world=20,world=40,start=middle"))) == 15
    # Several --only filters: trials matching any of them, in matrix order
    either = select_any(seed_trials, ["world=20,profile=full", "world=30,robots=2"])
    assert len(either) == 15 + 6
    assert [t.id for t in either] == [t.id for t in seed_trials if t in either]
    assert select_any(seed_trials, None) == seed_trials
    with pytest.raises(
        ConfigError,
        match=r"--only 'wrld=20': unknown key 'wrld' \(did you mean "
        r"'world'\?\)",
    ):
        parse_filter("wrld=20")


# --------------------------------------------------------------------------- config errors


def test_config_errors_name_file_and_key(tmp_path: Path) -> None:
    path = _write(tmp_path, {**_tiny(tmp_path), "robotz": [2]})
    with pytest.raises(
        ConfigError,
        match=rf"{path}: robotz: unknown key \(did you mean "
        r"'robots'\?\)",
    ):
        load_experiment(path)

    path = _write(tmp_path, _tiny(tmp_path, profiles={"trainig": {}}))
    with pytest.raises(
        ConfigError,
        match=rf"{path}: profiles.trainig: unknown profile 'trainig' "
        r"\(did you mean 'training'\?\)",
    ):
        load_experiment(path)

    path = _write(tmp_path, _tiny(tmp_path, profiles={"full": {"worlds": [120]}}))
    with pytest.raises(
        ConfigError,
        match=r"profiles.full.worlds: unknown world '120' \(did you "
        r"mean '12'\?\)",
    ):
        load_experiment(path)

    path = _write(tmp_path, _tiny(tmp_path, robots=[0]))
    with pytest.raises(ConfigError, match=rf"{path}: robots.0: "):
        load_experiment(path)

    child = _write(tmp_path, {"extends": "exp.yaml", "robots": [2]}, "child.yaml")
    _write(tmp_path, _tiny(tmp_path))
    with pytest.raises(ConfigError, match=r"child.yaml: name: an experiment that extends"):
        load_experiment(child)

    # A bad run-config override is caught before any trial runs, naming both files
    path = _write(tmp_path, _tiny(tmp_path, overrides={"comm.modle": "made_net"}))
    exp = load_experiment(path)
    with pytest.raises(
        ConfigError, match=r"comm.modle: unknown key \(did you mean 'model'\?\)"
    ) as e:
        check_configs(exp, expand(exp))
    assert str(path) in str(e.value) and "trial training-w12-r2-bottom_left-s1" in str(e.value)


# --------------------------------------------------------------------------- resume


def _summary(reason: str, *, t: float | None, joined: bool = True) -> dict:
    return {
        "stop_reason": reason,
        "agents_joined": joined,
        "exploration_time_s": t,
        "coverage": 0.96 if t is not None else 0.7,
        "sim_time_s": t if t is not None else 30.0,
        "wall_time_s": 12.0,
        "rtf": 2.5,
        "robots": {"r1": {"collisions": 1}, "r2": {"collisions": 2}},
        "coverage_curve": [[0.1, 0.4], [1.0, 0.7], [2.0, 0.96]],
    }


def test_rerun_skips_finished_trials_and_reruns_killed_ones(tmp_path: Path) -> None:
    exp = load_experiment(_write(tmp_path, _tiny(tmp_path)))
    out = exp.out_dir
    a, b, c, d = expand(exp)

    # a: row in the CSV; b: natural summary but no row (killed between the writes);
    # c: interrupted run; d: summary half written
    append_result(
        out,
        result_row(
            a,
            _summary("coverage 0.96 reached the target 0.95", t=20.0),
            run_dir=trial_dir(out, a),
            wall_s=30.0,
        ),
    )
    for trial, text in (
        (b, json.dumps(_summary("duration reached", t=None))),
        (c, json.dumps(_summary("interrupted", t=None))),
        (d, json.dumps(_summary("coverage 0.96 reached", t=2.0))[:40]),
    ):
        run_dir = clear_trial_dir(out, trial)
        (run_dir / "summary.json").write_text(text)

    p = plan(expand(exp), out)
    assert [t.id for t in p.done] == [a.id]
    assert [t.id for t, _ in p.recovered] == [b.id]
    assert [t.id for t in p.todo] == [c.id, d.id]
    recovered_row = p.recovered[0][1]
    assert recovered_row["reached"] is False and recovered_row["wall_s"] == 12.0

    # A start that never joined is not a result either
    run_dir = clear_trial_dir(out, b)
    (run_dir / "summary.json").write_text(
        json.dumps(_summary("duration reached", t=None, joined=False))
    )
    assert b in plan(expand(exp), out).todo

    # Rows come back typed; a trial's last row wins
    append_result(out, result_row(a, _summary("coverage 0.97", t=18.0), run_dir=trial_dir(out, a)))
    rows = read_results(out)
    assert len(rows) == 1
    row = rows[0]
    assert row["reached"] is True and row["exploration_time_s"] == 18.0
    assert row["robots"] == 2 and row["collisions"] == 3 and row["wall_s"] == 12.0

    # The folder of a trial about to rerun is emptied
    (trial_dir(out, c) / "logs" / "world.log").write_text("old")
    clear_trial_dir(out, c)
    assert not (trial_dir(out, c) / "summary.json").exists()
    assert list((trial_dir(out, c) / "logs").iterdir()) == []


# --------------------------------------------------------------------------- eta


def test_eta_from_finished_trials(tmp_path: Path) -> None:
    exp = load_experiment(_write(tmp_path, _tiny(tmp_path)))
    a, b, c, d = expand(exp)
    ref = {"12": {2: 40.0, 3: 20.0}}
    assert remaining_wall_s(pending=[b], running=[], rows=[], reference=ref, jobs=1) is None
    rows = [result_row(a, _summary("coverage", t=20.0), run_dir=tmp_path, wall_s=80.0)]
    rows = [{**r, "robots": int(r["robots"])} for r in rows]
    # b shares a's cell: its guess is a's sim time; c, d scale the reference like a did
    assert expected_sim_s(b, rows, reference=ref) == pytest.approx(20.0)
    assert expected_sim_s(c, rows, reference=ref) == pytest.approx(20.0 * 20.0 / 40.0)
    one = remaining_wall_s(pending=[b, c, d], running=[], rows=rows, reference=ref, jobs=1)
    two = remaining_wall_s(pending=[b, c, d], running=[], rows=rows, reference=ref, jobs=2)
    assert one is not None and two is not None and two == pytest.approx(one / 2)
    half_done = remaining_wall_s(
        pending=[c, d], running=[Running(b, 10.0)], rows=rows, reference=ref, jobs=1
    )
    assert half_done is not None and half_done < one
    assert remaining_wall_s(pending=[], running=[], rows=rows, reference=ref, jobs=1) == 0.0


# --------------------------------------------------------------------------- report


def test_report_from_synthetic_rows(tmp_path: Path) -> None:
    exp = load_experiment(
        _write(
            tmp_path,
            _tiny(tmp_path, reference={"source": "made up", "times_s": {12: {2: 100.0, 3: 50.0}}}),
        )
    )
    r2_bl, r2_mid, r3_bl, r3_mid = expand(exp)
    rows = [
        result_row(r2_bl, _summary("coverage", t=60.0), run_dir=tmp_path, wall_s=10.0),
        result_row(r2_mid, _summary("coverage", t=80.0), run_dir=tmp_path, wall_s=10.0),
        result_row(r3_bl, _summary("duration reached", t=None), run_dir=tmp_path, wall_s=10.0),
    ]
    for row in rows:
        append_result(exp.out_dir, row)
    rows = read_results(exp.out_dir)
    table = cells(expand(exp), rows, reference=exp.reference.times_s)
    c2, c3 = table
    assert (c2.robots, c2.expected, c2.run, c2.reached) == (2, 2, 2, 2)
    assert c2.mean_time_s == pytest.approx(70.0) and c2.below_reference is True
    assert (c3.run, c3.reached, c3.mean_time_s, c3.below_reference) == (1, 0, None, None)
    assert falls_with_team_size(table) is None  # the 3-robot cell has no time yet

    curves = {t: np.array([[0.0, 0.3], [5.0, 0.9], [9.0, 0.96]]) for t in (r2_bl, r2_mid)}
    sessions = [{"wall_s": 25.0, "trials_run": 3}, {"wall_s": 4.0, "trials_run": 0}]
    text = write_report(
        exp.out_dir,
        title="tiny",
        trials=expand(exp),
        rows=rows,
        curves=curves,
        sessions=sessions,
        reference=exp.reference.times_s,
        source="made up",
    )
    assert "| 12x12 | 70.0 / 100.0 = 0.70x (2/2) | - / 50.0 (0/2) ! | - |" in text
    assert "2 of 4 run" not in text and "3 of 4 run; 2 reached 95% (completion rate 50.0%" in text
    assert "cells below the reference, every trial reaching the target: 1 of 2" in text
    assert "wall time of the matrix on this machine: 25 s" in text
    assert "one after another would take 30 s" in text
    assert (exp.out_dir / "report.md").read_text() == text
    for picture in ("figure21.png", "coverage_curves.png"):
        assert (exp.out_dir / picture).stat().st_size > 5_000, picture

    # With both cells complete, the row's time falls with team size
    rows.append({**rows[0], "trial_id": r3_bl.id, "robots": 3, "exploration_time_s": 30.0})
    rows.append({**rows[0], "trial_id": r3_mid.id, "robots": 3, "exploration_time_s": 40.0})
    table = cells(expand(exp), rows, reference=exp.reference.times_s)
    assert falls_with_team_size(table) is True and table[1].below_reference is True


def test_report_compares_profiles_and_a_baseline(tmp_path: Path) -> None:
    """Training against full per cell, and a variant against its baseline experiment: the
    ratios come from the cells' means, and a cell with a failed trial has no ratio."""
    base_file = tmp_path / "base.yaml"  # profile order matters: the first is compared
    base_file.write_text(
        yaml.safe_dump(_tiny(tmp_path, profiles={"training": {}, "full": {}}), sort_keys=False)
    )
    variant = _write(
        tmp_path,
        {
            "extends": "base.yaml",
            "name": "lossy",
            "baseline": "base.yaml",
            "output": str(tmp_path / "lossy"),
            "profiles": {"full": None},
        },
        "lossy.yaml",
    )
    base, lossy = load_experiment(base_file), load_experiment(variant)
    assert {t.profile for t in expand(lossy)} == {"training"}  # null removed the full rows
    assert lossy.baseline == base_file.resolve()

    def rows_for(exp, times: dict[tuple[str, int], float | None]) -> list[dict]:
        out = []
        for t in expand(exp):
            value = times[(t.profile, t.robots)]
            reason = "coverage" if value is not None else "duration reached"
            out.append(
                {
                    **result_row(t, _summary(reason, t=value), run_dir=tmp_path, wall_s=1.0),
                    "robots": t.robots,
                }
            )
        return out

    base_rows = rows_for(
        base, {("training", 2): 60.0, ("training", 3): 40.0, ("full", 2): 50.0, ("full", 3): None}
    )
    lossy_rows = rows_for(lossy, {("training", 2): 90.0, ("training", 3): 50.0})
    base_table = cells(expand(base), base_rows, reference={})
    (train_vs_full,) = profile_comparisons(base_table)
    assert [p.ratio for p in train_vs_full.pairs] == [pytest.approx(1.2), None]

    lossy_table = cells(expand(lossy), lossy_rows, reference={})
    (against,) = baseline_comparisons(lossy_table, base_table, name="base")
    assert [p.ratio for p in against.pairs] == [pytest.approx(1.5), pytest.approx(1.25)]

    text = write_report(
        tmp_path / "lossy",
        title="lossy",
        trials=expand(lossy),
        rows=lossy_rows,
        curves={},
        sessions=[],
        reference={},
        baseline=("base", expand(base), base_rows),
    )
    assert "## Against `base`, profile `training`" in text
    assert "| 12x12 | 90.0 / 60.0 (1.50x) | 50.0 / 40.0 (1.25x) | 1.38x |" in text
    assert "mean ratio 1.38x (min 1.25x, max 1.50x); within 15 %: 0 of 2" in text


def test_sessions_side_by_side_count_once_and_share_results(tmp_path: Path) -> None:
    """Two shells on one experiment folder (`--only profile=full` beside the rest): the
    matrix's wall time is the time covered, and a trial the other session finished is not run
    again."""
    from usar_swarm.apps.experiment.report import matrix_wall_s
    from usar_swarm.apps.experiment.runner import finished_elsewhere

    sessions = [
        {"started": "2026-12-14T10:00:00", "wall_s": 600.0, "trials_run": 5},
        {"started": "2026-12-14T10:05:00", "wall_s": 600.0, "trials_run": 4},  # overlaps 300 s
        {"started": "2026-12-14T12:00:00", "wall_s": 100.0, "trials_run": 1},  # resumed later
        {"started": "2026-12-14T13:00:00", "wall_s": 50.0, "trials_run": 0},  # ran nothing
    ]
    assert matrix_wall_s(sessions) == pytest.approx(900.0 + 100.0)

    exp = load_experiment(_write(tmp_path, _tiny(tmp_path)))
    first, second, *_ = expand(exp)
    append_result(
        exp.out_dir, result_row(first, _summary("coverage", t=9.0), run_dir=tmp_path, wall_s=3.0)
    )
    assert finished_elsewhere(exp.out_dir, first) and not finished_elsewhere(exp.out_dir, second)


def test_a_trial_run_again_counts_for_the_session_that_ran_it_last() -> None:
    sessions = [
        {"code": "a" * 40, "trial_ids": ["t1", "t2", "t3"]},
        {"code": "b" * 40, "trial_ids": ["t3", "t4"]},
        {"code": "c" * 40, "trial_ids": ["gone"]},
    ]
    text = code_summary(sessions, {"t1", "t2", "t3", "t4"})
    assert text == f"`{'a' * 12}` (2 trials), `{'b' * 12}` (2 trials)"
