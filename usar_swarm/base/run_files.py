"""The files of a run folder: their schema, in code, and a checker a third party can run.

``summary.json`` is described by the pydantic models below (every key with its unit and
meaning, ``summary_version`` says which schema); the ``.npz`` layouts, the event kinds of
``events.jsonl`` and the records of ``radio/<robot>.jsonl`` by the tables beside them.
``docs/results.md`` is generated from this module (``python -m usar_swarm.apps.docgen
results``), and :func:`check_run_folder` checks a real run folder against it::

    python -m usar_swarm.base.run_files runs/demo-20261218-172746
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

SUMMARY_VERSION = 1
RESET_COUNTS = ("accepted", "done", "rejected")
DROP_CAUSES = ("range", "occlusion", "loss", "capacity", "injected", "unknown")


class _Schema(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _Open(BaseModel):
    """A record whose keys grow with the code that fills it (counters, stages)."""

    model_config = ConfigDict(extra="allow")


# --------------------------------------------------------------------------- per robot


class SlamSummary(_Schema):
    """The agent's SLAM pose estimates (``pose`` messages) against the ground truth."""

    ate_rmse_m: float = Field(
        description="absolute trajectory error, RMSE, no alignment (maps are anchored at the "
        "known start pose)"
    )
    ate_pct: float = Field(description="ate_rmse_m as a percentage of distance_m")
    ate_max_m: float = Field(description="largest absolute position error")
    distance_m: float = Field(description="ground-truth path length over the estimates' span")
    rpe_1s_m: float | None = Field(
        description="relative pose error over 1 s, translation RMSE; null when too short"
    )
    rpe_1s_rad: float | None = Field(description="relative pose error over 1 s, rotation RMSE")
    poses: int = Field(description="pose estimates scored")
    wheel_fallbacks: int = Field(
        description="estimates where ICP could not constrain the pose and wheel odometry was used"
    )


class MapSummary(_Schema):
    """The agent's last ``local_map`` against the truth on the same lattice (1-cell tolerance)."""

    accuracy: float = Field(
        description="share of known cells whose state matches the truth within one cell"
    )
    accuracy_strict: float = Field(description="the same without the one-cell tolerance")
    occupied_precision: float = Field(
        description="share of occupied cells within one cell of a truly occupied one"
    )
    occupied_recall: float = Field(
        description="share of the truth's obstacle surface cells in the observed area that have "
        "an occupied cell within one cell"
    )
    known_cells: int = Field(description="cells the map knows (free or occupied)")
    known_area_m2: float = Field(description="known_cells times the cell area")
    steep_cells_truth_seen: int = Field(
        description="truly too-steep floor cells (not obstacles) the map knows"
    )
    steep_cells_marked: int = Field(description="of those, the cells the map marks not traversable")
    stamp: float = Field(description="sim time (s) of the map scored")


class AgentDetail(_Open):
    """The agent's last ``status`` detail (``robots.<name>.agent``); a behaviour adds its own
    counters (``explore``, ``policy``, ``route``)."""

    behaviour: str = Field(description="agent.behaviour")
    ticks: int = Field(description="control ticks the agent answered")
    scans: int = Field(description="scans that arrived")
    late_scans: int = Field(
        description="lockstep ticks answered before that tick's scan, odometry and IMU had "
        "all arrived (after run.lockstep_timeout_s)"
    )
    skipped_scans: int = Field(
        description="scans replaced by a newer one before they were processed (fast, realtime)"
    )
    late_radio: int = Field(
        description="lockstep ticks served before every peer packet sent before them had arrived"
    )
    dropped: dict[str, int] = Field(
        description="messages the agent (its inbox, radio and map exchange) dropped, by reason"
    )
    dropped_by_key: dict[str, dict[str, int]] = Field(
        description="the same by Zenoh key (peer payloads: 'src/kind'), then reason"
    )
    handler_errors: dict[str, int] = Field(
        description="exceptions the agent's message handlers raised (counted, the agent went "
        "on), by handler"
    )
    slam: dict[str, float] = Field(
        description="scans, fallbacks (wheel odometry used), icp_ms_per_scan, "
        "mapping_ms_per_scan (wall ms), icp_cpu_ms_per_scan, mapping_cpu_ms_per_scan (CPU ms), "
        "fallbacks_<cause> (few_points, degenerate, disagreement), icp_held (ICP scans with a "
        "direction held to the wheels)"
    )
    slam_status: str = Field(description="the last pose's status: init, icp, wheel_fallback")
    cpu_ms: dict[str, float] | None = Field(
        None,
        description="CPU ms of the agent's main thread since it started, by stage: dispatch "
        "(decoding and checking messages), perception (SLAM, mapping), comm (radio, map "
        "exchange), behaviour (planning, navigation, the map's derived layers), publish "
        "(pose aside: map, command, status)",
    )
    explore: dict[str, Any] | None = Field(
        None,
        description="behaviour explore (and policy): done, done_at (sim s), reason, goal [x, y], "
        "goals_issued, outcomes (navigator outcome -> count), frontiers, plans, plan_ms",
    )
    policy: dict[str, Any] | None = Field(
        None,
        description="behaviour policy, of the last episode: episode, decisions, awaiting, "
        "reasons, stale_goals, invalid_goals, holds, decision_timeouts (protocol.md)",
    )


class MapError(_Schema):
    error: str = Field(description="why the map could not be scored")


class RobotSummary(_Schema):
    """One robot of the last episode (``robots.<name>``)."""

    distance_m: float = Field(description="ground-truth distance driven (10 Hz samples)")
    collisions: int = Field(description="contacts begun with obstacles, walls or robots")
    collisions_by_kind: dict[Literal["obstacle", "robot"], int] = Field(
        description="collisions split by what was hit (walls count as obstacle)"
    )
    scans: int = Field(description="lidar sweeps the world published to this robot")
    start: list[float] | None = Field(
        description="first ground-truth sample [x, y, yaw, z, roll, pitch] (m, rad)"
    )
    slam: SlamSummary | None = Field(
        None, description="absent when the agent sent fewer than two pose estimates"
    )
    map: MapSummary | MapError | None = Field(None, description="absent when the agent sent no map")
    agent: AgentDetail | None = Field(
        None, description="absent when no status of the agent arrived"
    )
    explored_share: float = Field(
        description="share of the reachable area this robot's own maps knew"
    )
    unique_share: float = Field(description="share of the reachable area only this robot knew")


# --------------------------------------------------------------------------- communication


class PairSummary(_Schema):
    """An unordered pair ``a-b`` of robots over the last episode's link tables."""

    connected_s: float = Field(description="sim seconds both directions were up")
    up_events: int = Field(description="times the pair came up (link_up events)")
    down_events: int = Field(description="times the pair went down (link_down events)")
    down_s_by_cause: dict[str, float] = Field(
        description="sim seconds down by the table's cause (range, occlusion, injected, loss: "
        "the first that held, in that order), so they sum to the down time"
    )
    scenario_down_s: float = Field(
        description="sim seconds a scenario event held the pair down, whatever cause came first"
    )


class CommTotals(_Schema):
    """The team's packets and bytes from every agent's final radio counters.

    ``sent = delivered + sum(dropped) + in_flight`` holds for packets and for bytes.
    """

    sent_packets: int = Field(description="packets the senders' radios were asked to send")
    delivered_packets: int = Field(description="packets receivers handed to their application")
    dropped_packets: dict[str, int] = Field(
        description="drops by cause, sender and receiver sides together; one cause per packet: "
        "the link table's (range, occlusion, injected, loss) or capacity, unknown (no table)"
    )
    in_flight_packets: int = Field(
        description="sent, neither delivered nor dropped when the counters were taken: "
        "in_transport_packets + held_packets"
    )
    in_transport_packets: int = Field(
        description="published by a sender, not (yet) arrived at its receiver"
    )
    held_packets: int = Field(description="arrived, held until their delivery time")
    scenario_dropped_packets: int = Field(
        description="drops on links a scenario event held down, whatever their cause: the "
        "packets the scenario stopped (a part of the drops, not an extra cause)"
    )
    sent_bytes: int = Field(description="as sent_packets, in bytes (body + 64 B header)")
    delivered_bytes: int = Field(description="as delivered_packets, in bytes")
    dropped_bytes: dict[str, int] = Field(description="as dropped_packets, in bytes")
    in_flight_bytes: int = Field(description="as in_flight_packets, in bytes")
    in_transport_bytes: int = Field(description="as in_transport_packets, in bytes")
    held_bytes: int = Field(description="as held_packets, in bytes")
    scenario_dropped_bytes: int = Field(description="as scenario_dropped_packets, in bytes")

    @model_validator(mode="after")
    def _adds_up(self) -> CommTotals:
        for unit in ("packets", "bytes"):
            sent = getattr(self, f"sent_{unit}")
            parts = (
                getattr(self, f"delivered_{unit}")
                + sum(getattr(self, f"dropped_{unit}").values())
                + getattr(self, f"in_flight_{unit}")
            )
            if sent != parts:
                raise ValueError(f"sent_{unit} {sent} != delivered + dropped + in flight {parts}")
        return self


class RobotComm(_Schema):
    radio: dict[str, Any] = Field(
        description="the agent's final radio counters (protocol.md, comm_stats): tx, rx, "
        "in_flight, in_flight_bytes, late_packets, lost_in_transport, table_seq"
    )
    exchange: dict[str, Any] = Field(
        description="its map exchange: team_hash, sources, versions, known_cells, peers, delta "
        "sizes (bytes), counts; without a shared frame also frames: aligned teammates, "
        "registration counts (attempts, refused_<reason>, new, refined, rejected, replaced) "
        "and registration_cpu_s"
    )


class CommSummary(_Schema):
    """The radio over the last episode (``comm``)."""

    model: str = Field(description="comm.model of the run")
    rate_hz: float = Field(description="link-table rate (comm.rate_hz)")
    link_tables: int = Field(description="link tables the world evaluated and published")
    events: list[dict[str, Any]] = Field(
        description="the scenario's events as run (scheduled and injected), config form"
    )
    pairs: dict[str, PairSummary] = Field(description="per unordered pair, key 'a-b'")
    totals: CommTotals
    agents_reporting: list[str] = Field(description="agents whose comm_stats arrived")
    agents_final: list[str] = Field(description="agents whose final comm_stats arrived")
    robots: dict[str, RobotComm] = Field(description="per robot, its last comm_stats")
    dropped_messages: dict[str, int] = Field(
        description="comm_stats and inject messages the world dropped, by reason"
    )
    dropped_by_key: dict[str, dict[str, int]] = Field(
        description="the same by Zenoh key, then reason"
    )
    handler_errors: dict[str, int] = Field(
        description="exceptions the comm_stats and inject handlers raised, by handler"
    )


# --------------------------------------------------------------------------- episodes


# --------------------------------------------------------------------------- robot frames


class ScoredTransform(_Schema):
    """One transform between robot frames an agent accepted, against the truth."""

    robot: str = Field(description="the agent that holds it (its own estimate or a teammate's)")
    a: str = Field(description="the frame it maps into")
    b: str = Field(description="the frame it maps from: T_a_b")
    accepted_at_s: float = Field(description="sim time it was first accepted")
    confidence: float = Field(description="the agent's confidence, 0..1, at its last report")
    error_m: float = Field(description="translation error at the last report, m")
    error_deg: float = Field(description="rotation error at the last report, degrees")
    max_error_m: float = Field(description="largest translation error over its reports, m")
    max_error_deg: float = Field(description="largest rotation error over its reports, degrees")
    reports: int = Field(description="frame reports that carried it")
    false_merge: bool = Field(description="max error beyond false_merge_threshold")


class FramesSummary(_Schema):
    """Robots without a shared frame (``robots.shared_frame: false`` or a start pose error):
    the transforms between their frames they accepted, scored by the world."""

    shared_frame: bool = Field(description="robots.shared_frame")
    start_pose_error: tuple[float, float] = Field(description="robots.start_pose_error (m, deg)")
    false_merge_threshold: tuple[float, float] = Field(
        description="(m, deg): an accepted transform further off merged maps wrongly"
    )
    accepted: int = Field(description="transforms scored (per holding agent and pair)")
    false_merges: int = Field(description="of them beyond false_merge_threshold")
    max_error_m: float = Field(description="largest translation error of any, m")
    max_error_deg: float = Field(description="largest rotation error of any, degrees")
    first_accepted_s: dict[str, float] = Field(
        description="'robot-teammate': when the robot first accepted its own estimate of the "
        "teammate's frame (sim s)"
    )
    transforms: list[ScoredTransform] = Field(
        description="every accepted transform, per agent holding it and frame pair"
    )
    rejected_reports: int = Field(description="reported edges naming a robot the world lacks")


class EpisodeRecord(_Schema):
    """One episode of the run (``episodes[]``; also the ``episode_end`` event)."""

    episode: int = Field(description="0, 1, … (one per reset)")
    world_seed: int = Field(description="the world's seed in this episode")
    sim_time_s: float = Field(description="sim seconds the episode ran")
    ticks: int = Field(description="control ticks of the episode")
    coverage: float = Field(description="team coverage at its end (share of reachable area)")
    exploration_time_s: float | None = Field(
        description="first coverage sample at or above coverage_target, null if never (sim s)"
    )
    stop_reason: str = Field(description="'reset' for all but the last; see stop_reason")
    wall_time_s: float = Field(description="wall seconds the episode ran")


class ProcessDeath(_Schema):
    """One death of an agent's process, as the launcher saw it."""

    t: float | None = Field(description="sim time (s) the world heard of it")
    code: int | None = Field(description="exit code; negative: killed by a signal")
    signal: str | None = Field(description="the signal's name (SIGKILL, ...) when killed by one")


class ProcessRecord(_Schema):
    """A robot's agent process over the run (``run.restart``)."""

    joins: int = Field(description="times its liveliness token appeared (1 without a death)")
    leaves: int = Field(description="times it went away (process ended or died)")
    deaths: list[ProcessDeath] = Field(description="every death the launcher reported")
    restarts: int = Field(description="times the launcher started it again")
    given_up: bool = Field(description="it died once more than run.restart.max_per_robot")


class VictimEntry(_Schema):
    """One victim of the world: where it is, who saw and who knew of it when."""

    x: float = Field(description="centre of its body, world frame (m)")
    y: float = Field(description="m")
    first_detected_s: float | None = Field(
        description="first thermal detection by any robot (sim s; the camera, ground truth)"
    )
    first_detected_by: str | None = Field(description="the robot of that detection")
    first_known_s: float | None = Field(
        description="first time a robot's known_victims list held it (sim s): found"
    )
    known_by: dict[str, float] = Field(
        description="per robot, the first time its list held it, own report or a teammate's"
    )
    estimate: list[float] | None = Field(
        description="[x, y] of the team's estimate (all robots' reports, deduplicated)"
    )
    error_m: float | None = Field(description="distance of the estimate from the victim (m)")
    sensor_error_m: float | None = Field(
        None,
        description="mean distance of its detections from it when placed with the robot's true "
        "pose (m): the camera's own error, without the agents' SLAM error",
    )


class VictimsSummary(_Schema):
    """The victims of a world with ``world.victims.count`` > 0, and how the team found them."""

    count: int = Field(description="victims in the world")
    found: int = Field(description="victims some robot knew of at the end")
    time_to_find_all_s: float | None = Field(
        description="when the last victim was first known to a robot (sim s); null if not all"
    )
    time_all_known_to_all_s: float | None = Field(
        description="when every robot knew of every victim (sim s); null if never"
    )
    localization_error_mean_m: float | None = Field(
        description="mean distance of the team's estimates from the found victims (m)"
    )
    localization_error_max_m: float | None = Field(description="the largest of those (m)")
    false_detections: int = Field(
        description="victims the team reports that match no victim (farther than 2 m)"
    )
    sensor_false_positives: int = Field(
        description="spurious detections the thermal cameras made (before confirmation)"
    )
    per_victim: dict[str, VictimEntry] = Field(description="per victim id (v1, v2, ...)")
    false_estimates: list[list[float]] = Field(description="[x, y] of each false detection")


class Summary(_Schema):
    """``summary.json``: the figures of a run; per-robot and comm figures are of its last
    episode, ``episodes`` has one record per episode."""

    summary_version: Literal[1] = Field(description="schema version of this file")
    world: str = Field(description="run.world_name")
    seed: int = Field(description="run.seed")
    mode: Literal["realtime", "fast", "lockstep"] = Field(description="run.mode")
    stop_reason: str = Field(
        description="why the run ended: 'duration reached', 'coverage C reached the target T', "
        "'every robot reports exploration done (coverage C)', 'N victims found (the target: M)', "
        "a ctl/stop reason, 'interrupted', "
        "'agents did not join', 'agents did not re-join after a reset'"
    )
    agents_joined: bool = Field(
        description="every robot's agent joined within run.startup_timeout_s (false: the clock "
        "never ran; the world exits 3)"
    )
    sim_time_s: float = Field(description="sim seconds of the last episode")
    wall_time_s: float = Field(description="wall seconds the last episode's clock ran")
    rtf: float | None = Field(description="sim_time_s / wall_time_s (real-time factor)")
    ticks: int = Field(description="control ticks of the last episode")
    robots: dict[str, RobotSummary] = Field(description="per robot name")
    dropped_messages: dict[str, int] = Field(
        description="messages the world counted and dropped, by reason (malformed, version, "
        "type, stale_episode, unknown_robot, …)"
    )
    dropped_by_key: dict[str, dict[str, int]] = Field(
        description="the same by Zenoh key, then reason (see docs/protocol.md, Validation)"
    )
    handler_errors: dict[str, int] = Field(
        description="exceptions the world's message handlers raised (counted, the world went "
        "on), by handler"
    )
    comm: CommSummary
    world_cpu_ms_per_sim_s: dict[str, float] = Field(
        description="the world main thread's CPU ms per sim second by stage (lidar, physics, "
        "sensors, …) and their total"
    )
    coverage: float = Field(
        description="the team's coverage at the end: share of the reachable free floor the "
        "robots' maps know (world side, from their local_map messages)"
    )
    coverage_target: float = Field(
        description="the share exploration_time_s refers to: run.until_coverage, else 0.95"
    )
    exploration_time_s: float | None = Field(
        description="first coverage sample at or above coverage_target (sim s); null if never"
    )
    time_to_95_s: float | None = Field(description="first sample at or above 0.95 (sim s)")
    reachable_area_m2: float = Field(
        description="free floor reachable from the start poses for the robot's footprint"
    )
    coverage_curve: list[tuple[float, float]] = Field(
        description="[sim s, coverage] samples, one per sim second plus the final one"
    )
    episode: int = Field(description="the last episode's number")
    world_seed: int = Field(description="the last episode's world seed")
    episodes: list[EpisodeRecord] = Field(description="every episode, the last one included")
    resets: dict[Literal["accepted", "done", "rejected"], int] = Field(
        description="reset requests accepted, completed and rejected"
    )
    processes: dict[str, ProcessRecord] = Field(
        description="per robot name, its agent's process: joins, deaths, restarts"
    )
    victims: VictimsSummary | None = Field(
        None, description="the victims and their finding; absent for a world without victims"
    )
    frames: FramesSummary | None = Field(
        None, description="robots in their own frames: the accepted transforms, scored"
    )


class Incomplete(_Schema):
    """What a run that lost its world server could not write, and why."""

    reason: str = Field(description="what ended the run, e.g. 'the world server died (SIGKILL)'")
    world_exit_code: int | None = Field(
        description="the world server's exit code (negative: signal)"
    )
    missing: list[str] = Field(description="result files of the schema that are not in the folder")
    present: list[str] = Field(description="result files that are (written during the run)")


class IncompleteSummary(_Schema):
    """``summary.json`` as the launcher writes it when the world server wrote none."""

    summary_version: Literal[1] = Field(description="schema version of this file")
    world: str = Field(description="run.world_name")
    seed: int = Field(description="run.seed")
    mode: Literal["realtime", "fast", "lockstep"] = Field(description="run.mode")
    stop_reason: str = Field(description="as incomplete.reason")
    incomplete: Incomplete
    last_stats: dict[str, Any] | None = Field(
        description="the world's last 1 Hz stats the launcher had (stamp, coverage, alive)"
    )
    exit_codes: dict[str, int | None] = Field(description="every process's exit code, by name")
    restarts: dict[str, int] = Field(description="per robot, its agent's restarts by the launcher")


# --------------------------------------------------------------------------- other files

TRAJECTORY_COLUMNS: tuple[tuple[str, str], ...] = (
    ("t", "sim time, s"),
    ("x", "base position, m (world frame)"),
    ("y", "m"),
    ("yaw", "rad"),
    ("z", "m"),
    ("roll", "rad"),
    ("pitch", "rad"),
)
COMMAND_COLUMNS: tuple[tuple[str, str], ...] = (
    ("t", "sim time the world applied the command, s"),
    ("tick", "the clock tick the command answered"),
    ("v", "commanded forward speed, m/s (before the world's clamping and ramping)"),
    ("w", "commanded yaw rate, rad/s"),
)
LAYERS: tuple[tuple[str, str, str], ...] = (
    ("log_odds", "float32 [rows, cols]", "occupancy log-odds (0 = unknown evidence)"),
    ("state", "int8 [rows, cols]", "-1 unknown, 0 free, 1 occupied"),
    ("traversability", "int8 [rows, cols]", "-1 unknown, 0 not traversable, 1 traversable"),
    ("origin", "float64 [2]", "world (x, y) of the corner of cell (0, 0), m"),
    ("resolution", "float64 []", "cell size, m"),
)
EVENT_KINDS: dict[str, str] = {
    "spawn": "a robot placed at its start pose (robot, x, y, yaw)",
    "comm_event_scheduled": "a scenario event of the config (index and the event's fields)",
    "caster_warm_up": "the lidar caster built its scene (wall_s)",
    "agent_joined": "an agent's liveliness token appeared (robot)",
    "agent_left": "an agent's liveliness token went away (robot)",
    "startup_timeout": "agents missing after run.startup_timeout_s (missing)",
    "start": "the clock starts (mode, robots, joined)",
    "link_up": "a pair's links both came up (robots [a, b])",
    "link_down": "a pair went down (robots, cause: the first direction's table cause)",
    "comm_event_start": "a scenario event became active (index and its fields)",
    "comm_event_end": "a scenario event ended (index and its fields)",
    "comm_inject_received": "an inject request arrived (the event's fields)",
    "comm_inject_rejected": "an inject request was refused (error)",
    "comm_event_injected": "an injected event starts (index, received_t and its fields)",
    "collision": "a contact began (robot, kind obstacle or robot, other)",
    "lockstep_timeout": "agents that did not answer a tick in run.lockstep_timeout_s (robots)",
    "map_timeout": "agents whose map of the period did not come in time (robots)",
    "reset_rejected": "a reset request refused (error)",
    "episode_end": "an episode ended (the episodes[] record)",
    "episode_start": "a reset's new episode began (episode, world_seed); sim times restart",
    "reset": "a reset completed (episode, world_seed, wall seconds by part)",
    "stop": "the run stops (reason)",
    "agent_died": "the launcher saw an agent's process die (robot, code, signal)",
    "agent_restarted": "the launcher started it again; it rejoins the run (robot)",
    "agent_given_up": "it died after its last restart (run.restart.max_per_robot) (robot, code)",
    "rejoin_timeout": "lockstep: a restarted agent did not rejoin in run.startup_timeout_s (robot)",
}
EVENT_FIELDS: tuple[tuple[str, str], ...] = (
    ("t", "sim time, s (rounded to 0.1 ms); restarts at 0 with each episode_start"),
    ("wall", "wall seconds since the world server started"),
    ("event", "the kind, one of the table below"),
)
RADIO_RECORDS: dict[str, str] = {
    "send": "t, src, dst, kind (beacon, map), bytes, seq, deliver_at (sim s)",
    "deliver": "t (when handed on), src, dst, kind, bytes, sent, deliver_at, seq",
    "drop": "side (tx: the sender's radio refused it, rx: the receiver's check did), t, src, "
    "dst, kind, bytes, cause, scenario (a scenario event held the link down), and on the rx "
    "side sent and seq",
}
RUN_FILES: tuple[tuple[str, str], ...] = (
    (
        "config.yaml",
        "the effective config, every default filled in (docs/config.md); "
        "`usar-swarm run <run>/config.yaml` runs it again",
    ),
    ("summary.json", "the run's figures (below)"),
    ("events.jsonl", "the world's event log, one JSON object per line (below)"),
    ("trajectories.npz", "ground truth per robot (below)"),
    ("commands.npz", "the commands the world applied per robot (below)"),
    ("world.json", "the world as built (format usar-swarm-world; `world.file` loads it)"),
    ("world.png", "the world with the trajectories and collisions"),
    ("coverage.png", "the coverage curve"),
    ("team_map.png", "the robots' merged map, trajectories, link changes and victims"),
    ("maps/<robot>.pgm, maps/<robot>.yaml", "the robot's final map as map_server files"),
    ("maps/<robot>_layers.npz", "the robot's final grid layers (below)"),
    ("radio/<robot>.jsonl", "the robot's radio log (below)"),
    ("logs/world.log, logs/<robot>.log", "each process's output (written by the launcher)"),
    (
        "record.mcap",
        "with `run --record`: every message of the world in MCAP (docs/protocol.md#recordings); "
        "`usar-swarm replay`, `usar-swarm export ros2`",
    ),
    ("logs/viewer.log", "with `run --view`: the viewer's output"),
    (
        "credentials/users.txt, credentials/<user>.json",
        "the run's Zenoh logins, 0600 (zenoh.security auth; docs/protocol.md, Access control)",
    ),
)


# --------------------------------------------------------------------------- the checker


def _npz_columns(path: Path, columns: int, problems: list[str], names: list[str]) -> None:
    with np.load(path) as data:
        if sorted(data.files) != sorted(names):
            problems.append(f"{path.name}: robots {sorted(data.files)}, summary has {names}")
        for name in data.files:
            arr = data[name]
            if arr.size and (arr.ndim != 2 or arr.shape[1] != columns):
                problems.append(f"{path.name}: {name} has shape {arr.shape}, want (n, {columns})")
            elif arr.size and np.any(np.diff(arr[:, 0]) < 0):
                problems.append(f"{path.name}: {name}: times run backwards")


def check_run_folder(run_dir: Path | str) -> list[str]:
    """Every way a run folder differs from the schema; empty when it matches."""
    run = Path(run_dir)
    problems: list[str] = []
    # summary.json
    try:
        text = (run / "summary.json").read_text()
        if '"incomplete"' in text:
            return _check_incomplete(run, IncompleteSummary.model_validate_json(text))
        summary = Summary.model_validate_json(text)
    except (OSError, ValidationError) as exc:
        return [f"summary.json: {exc}"]
    names = list(summary.robots)
    # config.yaml
    try:
        config = yaml.safe_load((run / "config.yaml").read_text())
        if not isinstance(config, dict) or "run" not in config:
            problems.append("config.yaml: not a run config")
    except (OSError, yaml.YAMLError) as exc:
        problems.append(f"config.yaml: {exc}")
    # The ground truth and commands
    _npz_columns(run / "trajectories.npz", len(TRAJECTORY_COLUMNS), problems, names)
    _npz_columns(run / "commands.npz", len(COMMAND_COLUMNS), problems, names)
    # The event log
    for k, line in enumerate((run / "events.jsonl").read_text().splitlines()):
        rec = json.loads(line)
        missing = [f for f, _ in EVENT_FIELDS if f not in rec]
        if missing or rec.get("event") not in EVENT_KINDS:
            problems.append(f"events.jsonl:{k + 1}: unknown event or missing {missing}: {line}")
    # world.json
    world = json.loads((run / "world.json").read_text())
    if world.get("format") != "usar-swarm-world" or "version" not in world:
        problems.append("world.json: not a usar-swarm-world file")
    # Per robot: maps, radio log, process log
    # logs/ is the launcher's: processes started by hand log wherever their shell sends it
    logs = (run / "logs").is_dir()
    for name in names:
        for rel in (f"maps/{name}.pgm", f"maps/{name}.yaml", *([f"logs/{name}.log"] * logs)):
            if not (run / rel).is_file():
                problems.append(f"{rel}: missing")
        layers = run / "maps" / f"{name}_layers.npz"
        if layers.is_file():
            with np.load(layers) as data:
                if sorted(data.files) != sorted(k for k, _, _ in LAYERS):
                    problems.append(f"{layers.name}: arrays {sorted(data.files)}")
                elif data["state"].shape != data["log_odds"].shape:
                    problems.append(f"{layers.name}: layers differ in shape")
        else:
            problems.append(f"maps/{name}_layers.npz: missing")
        radio = run / "radio" / f"{name}.jsonl"
        if radio.is_file():
            for k, line in enumerate(radio.read_text().splitlines()):
                if json.loads(line).get("ev") not in RADIO_RECORDS:
                    problems.append(f"radio/{name}.jsonl:{k + 1}: unknown record {line}")
        elif summary.comm.agents_reporting:
            problems.append(f"radio/{name}.jsonl: missing")
    if logs and not (run / "logs" / "world.log").is_file():
        problems.append("logs/world.log: missing")
    return problems


def _check_incomplete(run: Path, summary: IncompleteSummary) -> list[str]:
    """A run that lost its world server: the files it says are there are there and readable,
    the ones it says are missing are missing."""
    problems = []
    for rel in summary.incomplete.present:
        if not (run / rel).is_file():
            problems.append(f"{rel}: listed as present, missing")
    for rel in summary.incomplete.missing:
        if (run / rel).is_file():
            problems.append(f"{rel}: listed as missing, present")
    robots = sorted(summary.restarts)
    for name, columns in (
        ("trajectories.npz", len(TRAJECTORY_COLUMNS)),
        ("commands.npz", len(COMMAND_COLUMNS)),
    ):
        if (run / name).is_file():
            _npz_columns(run / name, columns, problems, robots)
    if (run / "events.jsonl").is_file():
        for k, line in enumerate((run / "events.jsonl").read_text().splitlines()):
            if json.loads(line).get("event") not in EVENT_KINDS:
                problems.append(f"events.jsonl:{k + 1}: unknown event: {line}")
    return problems


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m usar_swarm.base.run_files RUN_DIR", file=sys.stderr)
        return 2
    problems = check_run_folder(args[0])
    for line in problems:
        print(line)
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
