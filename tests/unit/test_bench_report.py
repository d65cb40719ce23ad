"""The bench's report: the last line carries the every-scan (lockstep) rates, fast mode stands
beside them with its share of scans, and the env and stage tables render what was measured."""

from __future__ import annotations

import io

from rich.console import Console

from usar_swarm.apps.benchmark import BenchReport, LidarFigures, TeamRun, every_scan_line, render
from usar_swarm.apps.env_bench import EnvRun


def _team(label: str, mode: str, rtf: float, scans_used: float) -> TeamRun:
    run = TeamRun(label, "full" if label == "full6" else "training", mode, 6, 40.0)
    run.rtf_overall = rtf
    run.scans_used = scans_used
    run.world_stage_ms = {"lidar": 300.0, "physics": 250.0, "total": 550.0}
    run.agent_stage_ms = {"perception": 200.0, "behaviour": 120.0}
    return run


def _report() -> BenchReport:
    report = BenchReport()
    report.lidar = [LidarFigures("embree", 6.5e6, 7e6, 6e6, 6.8e6, 2880, 12.0, 0.1)]
    report.teams = [
        _team("full6", "fast", 1.2, 0.33),
        _team("full6", "lockstep", 0.4, 1.0),
        _team("training4", "fast", 8.8, 0.12),
        _team("training4", "lockstep", 1.8, 1.0),
    ]
    env = EnvRun("policy_20x20", "training", 3, episodes=4, decisions=20, wall_s=60.0, sim_s=40.0)
    env.reset_s = [2.0, 3.0, 4.0]
    report.envs = [env]
    return report


def test_the_last_line_reports_the_lockstep_rates_not_the_fast_ones() -> None:
    assert _report().last_line() == "rays_per_core=6500000 rtf_full6=0.4 rtf_training4=1.8"


def test_fast_mode_stands_beside_with_its_share_of_scans() -> None:
    line = every_scan_line(_report())
    assert line == (
        "rtf full6: every scan 0.4, fast 1.2 (33 % of scans); "
        "training4: every scan 1.8, fast 8.8 (12 % of scans)"
    )


def test_env_rates_count_episodes_and_decisions_over_the_window() -> None:
    env = _report().envs[0]
    assert env.episodes_per_hour == 240.0
    assert env.decisions_per_s == 20 / 60.0


def test_render_prints_the_stage_and_env_tables() -> None:
    buf = io.StringIO()
    render(_report(), Console(file=buf, width=200))
    text = buf.getvalue()
    assert "CPU by stage" in text and "agent perception" in text and "world lidar" in text
    assert "PettingZoo env" in text and "policy_20x20" in text and "240" in text


def test_the_floor_counts_every_agents_slam_and_the_worlds_lidar_and_physics() -> None:
    run = _team("full6", "lockstep", 0.4, 1.0)
    assert run.floor_cpu_s != run.floor_cpu_s  # nan: no agent reported its SLAM CPU
    run.agent_slam_cpu_ms = 150.0
    # 6 agents x 150 + lidar 300 + physics 250 (the world's other stages are overhead)
    assert run.floor_cpu_s == (6 * 150.0 + 300.0 + 250.0) / 1e3
    run.cpu_per_sim_s = {"world": 0.7, "r1": 0.4}
    report = _report()
    report.teams = [run]
    buf = io.StringIO()
    render(report, Console(file=buf, width=220))
    assert "RTF at most" in buf.getvalue() and "1.45" in buf.getvalue()
