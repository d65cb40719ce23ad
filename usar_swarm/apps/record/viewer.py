"""``usar-swarm view``: a live Rerun view of one world, as an ordinary Zenoh client.

Zenoh callbacks only put each sample into a bounded queue (:data:`QUEUE_SIZE`); when the
viewer falls behind, what does not fit is dropped and counted by message type, so a slow
viewer never holds a publisher up. One thread decodes and logs. Sim time is the ``sim``
timeline. Nothing of this runs when no viewer is attached.

Entities:

| entity | what |
|---|---|
| ``world/boxes``, ``world/cylinders``, ``world/terrain`` | ground-truth walls, obstacles, terrain |
| ``robots/<r>/truth``, ``robots/<r>/truth_trail`` | true pose and trail |
| ``robots/<r>/estimate``, ``robots/<r>/estimate_trail`` | SLAM pose and trail |
| ``robots/<r>/scan``, ``robots/<r>/depth`` | latest lidar scan, camera depth, world frame |
| ``robots/<r>/goal``, ``robots/<r>/candidates`` | current goal, a policy's candidates |
| ``maps/<r>``, ``maps/team`` | each robot's occupancy map, the merged team map (images) |
| ``world/frontiers`` | frontier cells of the team map |
| ``links`` | the link graph, each link coloured by its state / drop cause |
| ``events`` | link changes and injected events (text log) |
| ``stats/coverage``, ``stats/rtf``, ``stats/bytes/<src>-<dst>`` | time series |
"""

from __future__ import annotations

import os
import queue
import time
import urllib.parse
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import zenoh
from rich.console import Console

from usar_swarm.apps.record import scene
from usar_swarm.apps.record.mounts import camera_mounts, mount_matrix
from usar_swarm.base import keys
from usar_swarm.base.codec import DropCounter, decode
from usar_swarm.base.config import Config, robot_model
from usar_swarm.base.messages import (
    Clock,
    Image,
    LinkTableMsg,
    LocalMap,
    PolicyObs,
    PoseEstimate,
    RadioPacket,
    Scan,
    Status,
    TruthPoses,
    WorldStats,
)
from usar_swarm.base.transport import guard

QUEUE_SIZE = 512  # samples waiting for the logging thread; beyond, dropped and counted
TRAIL = 2000  # points of a trail kept
MAP_EVERY_S = 1.0  # the team map and frontiers, at most this often (sim s)
APP_ID = "usar-swarm"
WEB_PORT = 9090
LINGER_S = 3.0  # wall s the viewer stays after the run's final clock
CONFIG_RETRY_S = 2.0  # wall s between asks for the world's config while it gives none


@dataclass
class ViewOptions:
    world: str = "w0"
    save: Path | None = None
    web: bool = False
    duration_s: float | None = None
    idle_s: float = 30.0  # end after this long without a message, once the run has begun


@dataclass
class ViewStats:
    logged: int = 0
    dropped: int = 0
    dropped_by_type: dict[str, int] = field(default_factory=dict)


class WorldView:
    """Logs decoded messages to the current Rerun recording."""

    def __init__(self) -> None:
        self.truth_trails: dict[str, deque] = defaultdict(lambda: deque(maxlen=TRAIL))
        self.est_trails: dict[str, deque] = defaultdict(lambda: deque(maxlen=TRAIL))
        self.base: dict[str, np.ndarray] = {}  # latest estimate (else truth) of each robot
        self.truth: dict[str, tuple[float, float]] = {}
        self.maps: dict[str, scene.Grid] = {}
        self.map_logged_at = -1e9
        self.links: tuple[np.ndarray, np.ndarray, list[str]] | None = None
        self.bytes: Counter[str] = Counter()
        self.bytes_second = -1
        self.camera_mount = mount_matrix((0.25, 0.06, 0.132, 0.0, 0.0, 0.0))  # the Jackal's
        self.depth_far_m = float("inf")  # depth at the far plane is no hit
        self.now = 0.0

    def configure(self, cfg: Config) -> None:
        """The ground-truth world (rebuilt from the config's seed or file), camera mounts."""
        from world_server.world import world_from_config

        radius = robot_model(cfg).radius_m
        self.world(world_from_config(cfg.world, seed=cfg.world_seed, robot_radius_m=radius))
        self.depth_far_m = cfg.sensors.camera.far_m
        left = camera_mounts(cfg).get("left")
        if left is not None:
            self.camera_mount = mount_matrix(left)

    def world(self, spec: Any) -> None:
        shapes = scene.world_shapes(spec)
        grey = (150, 150, 160)
        rr.log(
            "world/boxes",
            rr.Boxes3D(
                centers=shapes.box_centers,
                half_sizes=shapes.box_half_sizes,
                rotation_axis_angles=[
                    rr.RotationAxisAngle(axis=(0, 0, 1), radians=float(y)) for y in shapes.box_yaws
                ],
                colors=grey,
                fill_mode="solid",
            ),
            static=True,
        )
        if len(shapes.cyl_radii):
            rr.log(
                "world/cylinders",
                rr.Cylinders3D(
                    centers=shapes.cyl_centers,
                    radii=shapes.cyl_radii,
                    lengths=shapes.cyl_lengths,
                    colors=grey,
                    fill_mode="solid",
                ),
                static=True,
            )
        if spec.terrain is not None:
            t = spec.terrain
            ny, nx = t.heights.shape
            xs = np.linspace(-t.size[0] / 2, t.size[0] / 2, nx)
            ys = np.linspace(-t.size[1] / 2, t.size[1] / 2, ny)
            gx, gy = np.meshgrid(xs, ys)
            verts = np.stack([gx.ravel(), gy.ravel(), t.heights.ravel()], axis=1)
            idx = np.arange(nx * ny).reshape(ny, nx)
            a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
            tris = np.concatenate(
                [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
            )
            rr.log(
                "world/terrain",
                rr.Mesh3D(vertex_positions=verts, triangle_indices=tris),
                static=True,
            )

    def _time(self, stamp: float) -> None:
        self.now = max(self.now, stamp) if stamp >= self.now - 1.0 else stamp  # resets
        rr.set_time("sim", duration=float(stamp))

    def log(self, kind: str, msg: Any) -> None:
        getattr(self, f"_on_{kind}")(msg)

    def _on_clock(self, m: Clock) -> None:
        self._time(m.stamp)

    def _on_truth_poses(self, m: TruthPoses) -> None:
        self._time(m.stamp)
        for name, (x, y, z, yaw) in zip(m.names, m.poses.tolist(), strict=True):
            self.truth[name] = (x, y)
            trail = self.truth_trails[name]
            trail.append((x, y, z))
            rr.log(
                f"robots/{name}/truth",
                rr.Points3D([(x, y, z + 0.3)], radii=0.25, colors=(40, 180, 255), labels=[name]),
            )
            rr.log(
                f"robots/{name}/truth_trail", rr.LineStrips3D([list(trail)], colors=(40, 180, 255))
            )
            if name not in self.base:
                self.base[name] = mount_matrix((x, y, z, 0.0, 0.0, yaw))
        self._log_links()

    def _on_pose(self, m: PoseEstimate) -> None:
        self._time(m.stamp)
        self.base[m.robot] = np.asarray(m.matrix, dtype=np.float64)
        trail = self.est_trails[m.robot]
        trail.append((m.x, m.y, m.z))
        rr.log(
            f"robots/{m.robot}/estimate",
            rr.Points3D([(m.x, m.y, m.z + 0.3)], radii=0.18, colors=(255, 140, 0)),
        )
        rr.log(
            f"robots/{m.robot}/estimate_trail", rr.LineStrips3D([list(trail)], colors=(255, 140, 0))
        )

    def _on_scan(self, m: Scan) -> None:
        base = self.base.get(m.robot)
        if base is None:
            return
        self._time(m.stamp)
        pts = scene.scan_world(m, base, stride=2)
        rr.log(f"robots/{m.robot}/scan", rr.Points3D(pts, radii=0.03, colors=(230, 60, 60)))

    def _on_image(self, m: Image) -> None:
        base = self.base.get(m.robot)
        if base is None or m.depth is None:
            return
        self._time(m.stamp)
        pts = scene.depth_world(
            m.depth, m.hfov_deg, base @ self.camera_mount, far_m=self.depth_far_m
        )
        rr.log(f"robots/{m.robot}/depth", rr.Points3D(pts, radii=0.03, colors=(80, 220, 200)))

    def _on_local_map(self, m: LocalMap) -> None:
        self._time(m.stamp)
        grid = scene.Grid.of(m)
        self.maps[m.robot] = grid
        rr.log(f"maps/{m.robot}", rr.Image(grid.image()))
        if m.stamp - self.map_logged_at >= MAP_EVERY_S or m.stamp < self.map_logged_at:
            self.map_logged_at = m.stamp
            team = scene.merge(list(self.maps.values()))
            if team is not None:
                rr.log("maps/team", rr.Image(team.image()))
                front = scene.frontier_points(team)
                pts = np.concatenate([front, np.full((len(front), 1), 0.05, np.float32)], axis=1)
                rr.log("world/frontiers", rr.Points3D(pts, radii=0.05, colors=(255, 230, 0)))

    def _on_status(self, m: Status) -> None:
        explore = m.detail.get("explore")
        if isinstance(explore, dict) and explore.get("goal") is not None:
            self._time(m.stamp)
            x, y = explore["goal"][:2]
            rr.log(
                f"robots/{m.robot}/goal",
                rr.Points3D([(x, y, 0.1)], radii=0.2, colors=(255, 0, 200)),
            )

    def _on_policy_obs(self, m: PolicyObs) -> None:
        self._time(m.stamp)
        c = np.asarray(m.candidates[: m.n_candidates, :2], dtype=np.float32)
        pts = np.concatenate([c, np.full((len(c), 1), 0.1, np.float32)], axis=1)
        rr.log(f"robots/{m.robot}/candidates", rr.Points3D(pts, radii=0.15, colors=(200, 0, 255)))

    def _on_link_table(self, m: LinkTableMsg) -> None:
        self._time(m.stamp)
        prev = self.links
        causes = [str(c) for c in m.causes]
        self.links = (
            m.cause,
            m.injected if m.injected is not None else np.zeros_like(m.up),
            list(m.names),
        )
        names = list(m.names)
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                now = causes[m.cause[i, j]]
                before = causes[prev[0][i, j]] if prev is not None and prev[2] == names else None
                if before is not None and before != now:
                    level = "INFO" if now == "ok" else "WARN"
                    rr.log(
                        "events",
                        rr.TextLog(f"link {names[i]}-{names[j]}: {before} -> {now}", level=level),
                    )
        if m.injected is not None and (prev is None or not np.array_equal(prev[1], m.injected)):
            rr.log(
                "events",
                rr.TextLog(
                    f"injected event: {int(m.injected.sum())} links held down", level="WARN"
                ),
            )
        self._causes = causes
        self._log_links()

    def _log_links(self) -> None:
        if self.links is None:
            return
        cause, _, names = self.links
        causes = getattr(self, "_causes", [])
        strips, colours = [], []
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                a, b = self.truth.get(names[i]), self.truth.get(names[j])
                if a is None or b is None:
                    continue
                label = causes[cause[i, j]] if cause[i, j] < len(causes) else "ok"
                strips.append([(a[0], a[1], 0.6), (b[0], b[1], 0.6)])
                colours.append(scene.CAUSE_COLOURS.get(label, (128, 128, 128)))
        rr.log("links", rr.LineStrips3D(strips, colors=colours, radii=0.03))

    def _on_radio_packet(self, m: RadioPacket) -> None:
        second = int(m.sent)
        if second != self.bytes_second and self.bytes:
            rr.set_time("sim", duration=float(self.bytes_second + 1))
            for link, n in self.bytes.items():
                rr.log(f"stats/bytes/{link}", rr.Scalars(float(n)))
            self.bytes.clear()
        self.bytes_second = second
        self.bytes[f"{m.src}-{m.dst}"] += m.size

    def _on_world_stats(self, m: WorldStats) -> None:
        self._time(m.stamp)
        rr.log("stats/rtf", rr.Scalars(m.rtf))
        if m.coverage is not None:
            rr.log("stats/coverage", rr.Scalars(m.coverage))


_TYPES: dict[str, type] = {
    "clock": Clock,
    "truth/poses": TruthPoses,
    "pose": PoseEstimate,
    "scan": Scan,
    "camera/stereo": Image,
    "map": LocalMap,
    "status": Status,
    "obs": PolicyObs,
    "comm/links": LinkTableMsg,
    "metrics": WorldStats,
}
_KINDS = {
    Clock: "clock",
    TruthPoses: "truth_poses",
    PoseEstimate: "pose",
    Scan: "scan",
    Image: "image",
    LocalMap: "local_map",
    Status: "status",
    PolicyObs: "policy_obs",
    LinkTableMsg: "link_table",
    WorldStats: "world_stats",
    RadioPacket: "radio_packet",
}


def message_type(world: str, key: str) -> type | None:
    """The message type the viewer shows on ``key``, or None (not drawn)."""
    rest = key.removeprefix(keys.world(world) + "/")
    if rest.startswith("radio/"):
        return RadioPacket
    if rest.startswith("robot/"):
        rest = rest.split("/", 2)[2] if rest.count("/") >= 2 else ""
    return _TYPES.get(rest)


def blueprint() -> Any:
    """The layout: the 3D world beside the team map, the time series and the event log."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name="world", origin="/", contents=["world/**", "robots/**", "links"]
            ),
            rrb.Vertical(
                rrb.Spatial2DView(name="team map", origin="maps/team"),
                rrb.TimeSeriesView(name="coverage, RTF, bytes", origin="stats"),
                rrb.TextLogView(name="events", origin="events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _start_sink(opts: ViewOptions, console: Console) -> bool:
    """Where the stream goes; True when this process serves it (the web viewer)."""
    layout = blueprint()
    if opts.save is not None:
        rr.save(opts.save, default_blueprint=layout)
        console.print(f"viewer: writing {opts.save}")
        return False
    if not opts.web and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        rr.spawn(default_blueprint=layout)
        return False
    uri = rr.serve_grpc(default_blueprint=layout)
    rr.serve_web_viewer(web_port=WEB_PORT, connect_to=uri, open_browser=False)
    url = f"http://127.0.0.1:{WEB_PORT}/?url={urllib.parse.quote(uri, safe='')}"
    console.print(f"viewer: open {url}")
    print(f"web viewer {url}", flush=True)
    return True


def _world_config(session: zenoh.Session, world: str, timeout_s: float) -> Config | None:
    """The config the world answers on ``usar/<w>/config`` (None if it does not)."""
    from usar_swarm.base.config.loader import config_from_yaml_text

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in session.get(keys.config(world), timeout=1.0):
            if reply.ok is not None:
                return config_from_yaml_text(reply.ok.payload.to_bytes().decode())
        time.sleep(0.2)
    return None


def run_viewer(session: zenoh.Session, opts: ViewOptions, *, console: Console) -> ViewStats:
    """Show world ``opts.world`` until its run ends (a clock with ``running`` false, or
    ``idle_s`` without messages), ``duration_s`` passes, or Ctrl-C."""
    rr.init(APP_ID)
    serving = _start_sink(opts, console)
    stats = ViewStats()
    drops = DropCounter(label="viewer")
    dropped: Counter[str] = Counter()
    inbox: queue.Queue[tuple[type, str, bytes]] = queue.Queue(maxsize=QUEUE_SIZE)

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        kind = message_type(opts.world, key)
        if kind is None:
            return
        try:
            inbox.put_nowait((kind, key, sample.payload.to_bytes()))
        except queue.Full:
            dropped[_KINDS[kind]] += 1

    sub = session.declare_subscriber(
        f"{keys.world(opts.world)}/**", guard("view", on_sample, drops)
    )
    view = WorldView()
    configured = False
    ask_at = 0.0  # when to ask the world for its config (again)
    started = time.monotonic()
    last = time.monotonic()
    seen = False
    ends: float | None = None  # wall time to stop at, once the run is over
    try:
        while True:
            now = time.monotonic()
            if not configured and now >= ask_at:
                # The world may still be starting: ask again until it answers
                cfg = _world_config(session, opts.world, timeout_s=1.0)
                if cfg is not None:
                    view.configure(cfg)
                    configured = True
                ask_at = now + CONFIG_RETRY_S
            if opts.duration_s is not None and now - started > opts.duration_s:
                break
            if seen and now - last > opts.idle_s or ends is not None and now > ends:
                break
            try:
                kind, key, payload = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            last, seen = now, True
            msg = decode(payload, kind, drops, key=key)
            if msg is None:
                continue
            try:
                view.log(_KINDS[kind], msg)
            except Exception as exc:  # a message the view cannot draw: counted, never fatal
                drops.add_error(f"view_{_KINDS[kind]}", exc)
            stats.logged += 1
            if isinstance(msg, Clock) and not msg.running:
                # The agents' last maps and statuses follow the final clock
                ends = now + LINGER_S if ends is None else ends
            if ends is not None and now > ends:
                break
        if not configured:
            console.print(f"[yellow]viewer: world {opts.world!r} gave no config[/yellow]")
        if serving:  # the web viewer's data lives in this process: serve on
            console.print("viewer: the run is over; serving until Ctrl-C")
            while opts.duration_s is None or time.monotonic() - started < opts.duration_s:
                time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        stats.dropped = sum(dropped.values())
        stats.dropped_by_type = dict(dropped)
        rr.log("stats/viewer_dropped", rr.TextLog(f"dropped (slow viewer): {dict(dropped)}"))
        rr.disconnect()
    return stats
