"""``usar-swarm bench``: how fast the simulator is on this machine. It measures, never tunes.

Three parts, each on realistic data:

1. **lidar**: rays/s per core of every caster backend in a generated 30 x 30 m world with 6
   robots, cast in per-physics-step batches (as the world server casts them) and as full
   sweeps, and the share of rays on which all backends agree within 1 cm;
2. **stages**: milliseconds per stage in this process. The world server's own simulation core
   (``world_server.sim.Sim``, no Zenoh) steps 6 wandering robots, timed by the stages the
   server's own clock books (drive, physics, caster sync, lidar, sensors, contacts); one robot's
   scans and odometry then go through the agent's own ``Perception`` (ICP, mapping), its map
   through the team exchange (a delta merge), the truth grid through the planner (A*), and a
   full ``Scan`` through the codec;
3. **team**: the real-time factor of real runs, every process on this machine, for (a) 6 robots,
   40 x 40 m, ``full`` profile and (b) 4 robots, 30 x 30 m, ``training`` profile, in ``fast``
   and ``lockstep`` mode, with the CPU share of each process. The headline figures are the
   lockstep ones, every scan used: the rate a trainer gets; ``fast`` mode, where agents skip
   the scans they cannot keep up with, is the world's speed and is shown beside, with the
   share of scans it used;
4. **env**: the PettingZoo env's episodes per hour and decisions per second
   (``usar_swarm.apps.env_bench``), 3 robots, ``training`` profile, the built-in greedy choice.

"Per core" figures divide by this process's CPU time, not wall time: the machine is shared,
and CPU time is what other processes cannot inflate (both casters cast on the calling thread).
PyBullet is imported inside functions only, as everywhere in ``usar_swarm``.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from rich.console import Console
from rich.table import Table

from usar_swarm.base.config import Config
from usar_swarm.base.config.models import ClockMode, LidarConfig
from usar_swarm.base.config.profiles import load_config_with_profile
from usar_swarm.base.messages import Odom, Scan

if TYPE_CHECKING:
    from robot_agent.perception import Perception
    from usar_swarm.apps.env_bench import EnvRun
    from world_server.sensors.casters import RayCaster

Array = np.ndarray
Batch = tuple[np.ndarray, np.ndarray, int]  # origins, unit directions, the casting robot

AGREE_TOLERANCE_M = 0.01
LIDAR_WORLD_M = 30.0
LIDAR_ROBOTS = 6


# --------------------------------------------------------------------------- timing


@dataclass
class Timing:
    """Wall and CPU milliseconds of repeated runs of one stage."""

    wall_ms: list[float] = field(default_factory=list)
    cpu_ms: list[float] = field(default_factory=list)

    @contextlib.contextmanager
    def time(self) -> Iterator[None]:
        w0, c0 = time.perf_counter(), time.thread_time()
        yield
        self.cpu_ms.append((time.thread_time() - c0) * 1e3)
        self.wall_ms.append((time.perf_counter() - w0) * 1e3)

    def add(self, wall_ms: float, cpu_ms: float) -> None:
        self.wall_ms.append(wall_ms)
        self.cpu_ms.append(cpu_ms)


@dataclass(frozen=True)
class Stage:
    """One row of the stage table: medians (and the 90th percentile) over ``n`` runs."""

    name: str
    wall_ms: float
    p90_ms: float
    cpu_ms: float
    n: int
    note: str = ""

    @classmethod
    def of(cls, name: str, timing: Timing, *, note: str = "", skip: int = 0) -> Stage:
        """Summarize ``timing``, leaving out its first ``skip`` runs (warm-up)."""
        wall = timing.wall_ms[skip:] or timing.wall_ms
        cpu = timing.cpu_ms[skip:] or timing.cpu_ms
        if not wall:
            return cls(name, math.nan, math.nan, math.nan, 0, note)
        return cls(
            name,
            statistics.median(wall),
            float(np.percentile(wall, 90)),
            statistics.median(cpu),
            len(wall),
            note,
        )


def repeat(fn: Callable[[], object], n: int) -> Timing:
    timing = Timing()
    for _ in range(n):
        with timing.time():
            fn()
    return timing


# --------------------------------------------------------------------------- in-process world


def bench_config(profile: str | None, *, size_m: float, robots: int, seed: int) -> Config:
    """A run config of one of the seed thesis' validation worlds with a profile laid over."""
    overrides: dict[str, Any] = {
        "world.size_m": [size_m, size_m],
        "world.obstacles.density": 0.06,
        "robots.count": robots,
        "run.seed": seed,
    }
    return load_config_with_profile(None, profile=profile, overrides=overrides)


class BenchWorld:
    """The world server's simulation core (``world_server.sim.Sim``, no Zenoh) and a caster of
    every backend over its scene, so the timings are the server's own code paths."""

    def __init__(self, config: Config, *, backends: Sequence[str]) -> None:
        from world_server.sim import Sim

        self.cfg = config
        self.laps = StepLaps()
        self.sim = Sim.from_config(config, publish=_discard, laps=self.laps)
        self.model = self.sim.model
        self.spec = self.sim.spec
        self.names = list(self.sim.robots)
        self.robots = [r.robot for r in self.sim.robots.values()]
        self.starts = [r.start for r in self.sim.robots.values()]
        self.casters: dict[str, RayCaster] = {}
        self.sync_ms: dict[str, float] = {}
        for name in backends:
            t0 = time.perf_counter()
            self.casters[name] = self.sim.make_caster(name)
            self.sync_ms[name] = (time.perf_counter() - t0) * 1e3
        # What a world reset pays: the static scene re-read, the robots' meshes kept
        self.resync_ms: dict[str, float] = {}
        for name, caster in self.casters.items():
            t0 = time.perf_counter()
            caster.sync_static(**self.sim.caster_options(name))
            self.resync_ms[name] = (time.perf_counter() - t0) * 1e3

    def settle(self, steps: int = 50) -> None:
        """Let the robots come to rest on the ground before anything is measured."""
        import pybullet as p

        for _ in range(steps):
            p.stepSimulation(physicsClientId=self.sim.client)
        for caster in [*self.casters.values(), self.sim.caster]:
            caster.update_dynamic()

    def sensor_poses(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return [r.link_pose(self.model.lidar_link) for r in self.robots]

    def close(self) -> None:
        self.sim.close()


def _discard(robot: str, topic: str, msg: object) -> None:
    """Where the sim's messages go while no loop listens."""


# --------------------------------------------------------------------------- 1. lidar


@dataclass(frozen=True)
class LidarFigures:
    """Throughput of one backend, rays per CPU second (= per core) and per wall second."""

    backend: str
    step_per_core: float
    sweep_per_core: float
    step_per_wall: float
    sweep_per_wall: float
    rays_per_step_batch: int
    sync_ms: float
    update_dynamic_ms: float
    resync_ms: float = math.nan


def _rays_per_s(
    casts: list[Callable[[], np.ndarray]], rays: int, repeats: int
) -> tuple[float, float, list[np.ndarray]]:
    """Best of ``repeats`` passes over ``casts`` (``rays`` in all): per CPU s, per wall s."""
    best_cpu = best_wall = 0.0
    out: list[np.ndarray] = []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = [cast() for cast in casts]
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        best_cpu = max(best_cpu, rays / max(cpu, 1e-9))
        best_wall = max(best_wall, rays / max(wall, 1e-9))
    return best_cpu, best_wall, out


def _one_cast(caster: RayCaster, batch: Batch) -> Callable[[], np.ndarray]:
    origin, dirs, body = batch
    return lambda: caster.cast(origin, dirs, 100.0, exclude_robot=body)


def _fan_cast(caster: RayCaster, batches: Sequence[Batch]) -> Callable[[], np.ndarray]:
    """Every robot's batch of one step in one ``cast_fans`` call, as the world casts them."""
    origins = np.array([o[0] for o, _, _ in batches])
    dirs = np.concatenate([d for _, d, _ in batches])
    counts = [len(d) for _, d, _ in batches]
    bodies = [b for _, _, b in batches]
    return lambda: caster.cast_fans(origins, dirs, counts, 100.0, exclude_robots=bodies)


def lidar_throughput(
    world: BenchWorld, *, lidar: LidarConfig, repeats: int, robots: int | None = None
) -> tuple[list[LidarFigures], float, int]:
    """Per backend figures, and the share of full-sweep rays all backends agree on (1 cm).

    Every robot's sensor casts the ``lidar`` pattern (or the first ``robots``: the reference
    backend is slow), split per physics step as the world server splits a sweep; a step's
    batches of all robots go in one ``cast_fans`` call, as the world server casts them."""
    from world_server.sensors.lidar import LidarSweep

    sweep = LidarSweep(lidar)
    cols = sweep.pattern.cols
    per_step = max(1, round(cols * world.cfg.run.physics_dt_s * lidar.rate_hz))
    step_batches: list[list[Batch]] = [[] for _ in range(0, cols, per_step)]
    sweep_batches: list[Batch] = []
    casting = list(zip(world.robots, world.sensor_poses(), strict=True))[:robots]
    for robot, (pos, rot) in casting:
        for k, s in enumerate(range(0, cols, per_step)):
            batch = np.arange(s, min(s + per_step, cols))
            d = np.ascontiguousarray(sweep.directions(batch) @ rot.T)
            step_batches[k].append((np.broadcast_to(pos, d.shape).copy(), d, robot.body_id))
        d = np.ascontiguousarray(sweep.directions(np.arange(cols)) @ rot.T)
        sweep_batches.append((np.broadcast_to(pos, d.shape).copy(), d, robot.body_id))
    rays = sum(len(d) for _, d, _ in sweep_batches)

    figures, distances = [], []
    for name, caster in world.casters.items():
        origin, dirs, body = sweep_batches[0]
        caster.cast(origin, dirs, 100.0, exclude_robot=body)  # warm-up (JIT) on real rays
        reps = repeats if name != "bullet" else 1  # the reference is slow and steady
        fans = [_fan_cast(caster, step) for step in step_batches]
        step_cpu, step_wall, _ = _rays_per_s(fans, rays, reps)
        singles = [_one_cast(caster, b) for b in sweep_batches]
        sweep_cpu, sweep_wall, dist = _rays_per_s(singles, rays, reps)
        distances.append(np.concatenate(dist))
        upd = repeat(caster.update_dynamic, 40)
        figures.append(
            LidarFigures(
                name,
                step_cpu,
                sweep_cpu,
                step_wall,
                sweep_wall,
                per_step * sweep.pattern.rings * len(casting),
                world.sync_ms[name],
                statistics.median(upd.cpu_ms),
                world.resync_ms[name],
            )
        )
    # Agreement: every backend against the first (inf = no hit within range; both inf agree)
    ref = distances[0]
    agree = np.ones(len(ref), bool)
    for other in distances[1:]:
        both_inf = np.isinf(ref) & np.isinf(other)
        with np.errstate(invalid="ignore"):
            close = np.abs(ref - other) <= AGREE_TOLERANCE_M
        agree &= both_inf | close
    return figures, float(agree.mean()), len(ref)


@dataclass(frozen=True)
class CameraFigures:
    """Depth camera throughput: every robot's image of one step in one cast (as the world
    casts them), per CPU second of the casting thread (= per core) and per wall second."""

    width: int
    height: int
    cameras: int
    images_per_core: float
    rays_per_core: float
    images_per_wall: float
    valid_share: float  # pixels with a depth (the rest: nothing within range)


def camera_throughput(world: BenchWorld, *, repeats: int, profile: str = "seed") -> CameraFigures:
    """The ``profile``'s depth camera on every robot of ``world``, cast with embree through
    ``fire_depth_cameras``, the world server's own call."""
    from usar_swarm.base.config.profiles import load_config_with_profile
    from world_server.sensors.depth_camera import DepthCamera, fire_depth_cameras

    cfg = load_config_with_profile(None, profile=profile).sensors.depth_camera
    link = world.model.camera_link
    if link is None:
        raise ValueError(f"robot model {world.model.name!r} has no camera_link")
    cameras = [DepthCamera(cfg, rng=np.random.default_rng(k)) for k in range(len(world.robots))]
    poses = [r.link_pose(link) for r in world.robots]
    bodies = [r.body_id for r in world.robots]
    caster = world.casters["embree"]

    def cast() -> list[np.ndarray]:
        return fire_depth_cameras(cameras, poses, caster, exclude_robots=bodies)

    images = cast()  # warm-up (JIT)
    n = len(cameras)
    best_cpu = best_wall = 0.0
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(5):
            images = cast()
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        best_cpu = max(best_cpu, 5 * n / max(cpu, 1e-9))
        best_wall = max(best_wall, 5 * n / max(wall, 1e-9))
    valid = float(np.mean([(im > 0).mean() for im in images]))
    pixels = cfg.width * cfg.height
    return CameraFigures(cfg.width, cfg.height, n, best_cpu, best_cpu * pixels, best_wall, valid)


# --------------------------------------------------------------------------- 2. stages


class StepLaps:
    """The sim's stage laps (``Sim.step`` calls ``lap``) of one step: wall and CPU ms by stage."""

    def __init__(self) -> None:
        self.ms: dict[str, tuple[float, float]] = {}
        self.restart()

    def restart(self) -> None:
        """A new step: forget the laps so far, count from now."""
        self.ms = {}
        self._wall, self._cpu = time.perf_counter(), time.thread_time()

    def lap(self, stage: str) -> None:
        wall, cpu = time.perf_counter(), time.thread_time()
        w, c = self.ms.get(stage, (0.0, 0.0))
        self.ms[stage] = (w + (wall - self._wall) * 1e3, c + (cpu - self._cpu) * 1e3)
        self._wall, self._cpu = wall, cpu

    def book(self, timing: Timing, *stages: str) -> bool:
        """Add the sum of ``stages`` of this step to ``timing``; False if none of them ran."""
        ran = [self.ms[s] for s in stages if s in self.ms]
        if ran:
            timing.add(sum(w for w, _ in ran), sum(c for _, c in ran))
        return bool(ran)


@dataclass
class SimTrace:
    """What the stepping measured, and one robot's messages in arrival order."""

    physics: Timing = field(default_factory=Timing)
    sync: Timing = field(default_factory=Timing)
    lidar: Timing = field(default_factory=Timing)
    cast: Timing = field(default_factory=Timing)
    other: Timing = field(default_factory=Timing)
    rays: int = 0
    sweeps: int = 0
    events: list[tuple[str, Any]] = field(default_factory=list)
    last_scan: Scan | None = None


class TimedCaster:
    """A caster whose ``cast_fans`` (the lidars' cast) is timed and its rays counted."""

    name: ClassVar[str] = "timed"

    def __init__(self, caster: RayCaster) -> None:
        self.caster = caster
        self.reset()

    def reset(self) -> None:
        self.wall_s = self.cpu_s = 0.0
        self.rays = 0

    def sync(self, client_id: int, *, robots: Iterable[Any] | None = None) -> None:
        self.caster.sync(client_id, robots=robots)

    def sync_static(
        self, *, heightfields: Sequence[Any] = (), triangles: Sequence[Any] = ()
    ) -> None:
        self.caster.sync_static(heightfields=heightfields, triangles=triangles)

    def update_dynamic(self) -> None:
        self.caster.update_dynamic()

    def cast(self, origins: Array, directions: Array, max_range: float, **kw: Any) -> Array:
        return self.caster.cast(origins, directions, max_range, **kw)

    def cast_fans(
        self, origins: Array, directions: Array, counts: Any, max_range: float, **kw: Any
    ) -> Array:
        w0, c0 = time.perf_counter(), time.thread_time()
        out = self.caster.cast_fans(origins, directions, counts, max_range, **kw)
        self.cpu_s += time.thread_time() - c0
        self.wall_s += time.perf_counter() - w0
        self.rays += len(directions)
        return out


def simulate(world: BenchWorld, *, sim_s: float, record: int = 0) -> SimTrace:
    """Step the world server's ``Sim`` with wander commands each control tick, and time its
    stages per step. Its messages are encoded as the server encodes them, not published;
    robot ``record``'s odometry, scans and ticks are kept for the perception replay."""
    from robot_agent.behaviours import Observation
    from robot_agent.behaviours.wander import Wander
    from usar_swarm.base.codec import encode

    cfg, model, sim, laps = world.cfg, world.model, world.sim, world.laps
    steps_per_tick = round(cfg.run.control_dt_s / cfg.run.physics_dt_s)
    behaviours = [
        Wander(cfg=cfg.agent.wander, model=model, seed=i) for i in range(len(world.names))
    ]
    trace = SimTrace()
    recorded = world.names[record]
    scans: dict[str, Scan] = {}
    odoms: dict[str, Odom] = {}

    def publish(robot: str, topic: str, msg: Any) -> None:
        encode(msg)
        if topic == "scan":
            trace.sweeps += 1
            scans[robot] = msg
            if robot == recorded:
                trace.events.append(("scan", msg))
                trace.last_scan = msg
        elif topic == "odom":
            odoms[robot] = msg
            if robot == recorded:
                trace.events.append(("odom", msg))

    timed = TimedCaster(sim.caster)
    sim.publish, sim.caster = publish, timed
    try:
        sim.warm_up_caster()
        for k in range(round(sim_s / cfg.run.physics_dt_s)):
            # Control tick: each robot's behaviour answers from its newest scan
            if k % steps_per_tick == 0:
                for name, beh in zip(world.names, behaviours, strict=True):
                    obs = Observation(now=sim.t, scan=scans.get(name), odom=odoms.get(name))
                    v, w = beh.step(obs)
                    sim.command(name, v=v, w=w, tick=k // steps_per_tick)
                trace.events.append(("tick", sim.t))
            # One physics step, its stages timed
            laps.restart()
            timed.reset()
            sim.step()
            laps.book(trace.physics, "drive", "physics")
            laps.book(trace.sync, "caster_sync")
            if laps.book(trace.lidar, "lidar"):
                trace.cast.add(timed.wall_s * 1e3, timed.cpu_s * 1e3)
                trace.rays += timed.rays
            laps.book(trace.other, "sensors", "contacts")
    finally:
        sim.publish, sim.caster = _discard, timed.caster
    return trace


def replay_perception(
    world: BenchWorld, trace: SimTrace, *, record: int = 0
) -> tuple[Perception, Timing, Timing]:
    """Feed robot ``record``'s messages to the agent's ``Perception`` as the agent does: odometry
    as it arrives, the newest scan at the next control tick. Per-scan ICP and mapping ms."""
    from robot_agent.perception import Perception
    from usar_swarm.base.geometry import pose_matrix

    perception = Perception(world.cfg, world.model, pose_matrix(*world.starts[record]))
    icp, mapping = Timing(), Timing()  # the first scan includes set-up and numba cache loads
    pending: Scan | None = None
    for kind, item in trace.events:
        if kind == "odom":
            perception.add_odom(item)
        elif kind == "scan":
            pending = item
        elif kind == "tick" and pending is not None:
            before = (perception.times.icp_ms, perception.times.mapping_ms)
            c0 = time.thread_time()
            perception.add_scan(pending)
            cpu = (time.thread_time() - c0) * 1e3
            d_icp = perception.times.icp_ms - before[0]
            d_map = perception.times.mapping_ms - before[1]
            share = d_icp / max(d_icp + d_map, 1e-9)  # split the CPU time as the wall time
            icp.add(d_icp, cpu * share)
            mapping.add(d_map, cpu * (1 - share))
            pending = None
    return perception, icp, mapping


def stage_timings(
    world: BenchWorld, *, sim_s: float, repeats: int, console: Console
) -> list[Stage]:
    """Milliseconds per stage on ``world`` with its config (profile) and 6 robots."""
    from robot_agent.comm_node import grid_on_lattice
    from robot_agent.exchange import GridSpec, MapExchange
    from robot_agent.nav import AStarPlanner, build_costmap
    from usar_swarm.base.codec import decode, encode
    from world_server.world import truth_grid

    cfg = world.cfg
    backend = cfg.sensors.lidar.backend
    console.log(f"stages: {sim_s:.0f} s of sim with {LIDAR_ROBOTS} robots ({backend} lidar)")
    trace = simulate(world, sim_s=sim_s)
    lid = cfg.sensors.lidar
    per_sweep = lid.rings * lid.horizontal_resolution
    steps_per_tick = round(cfg.run.control_dt_s / cfg.run.physics_dt_s)
    every = lid.cast_every_steps
    cast_label = "physics step" if every == 1 else f"cast (every {every} steps)"

    # Ray cast of one robot's sweep: all cast time of the run over the sweeps it amounts to
    sweeps_cast = trace.rays / per_sweep
    cast_sweep = Stage(
        "ray cast, one robot's sweep",
        sum(trace.cast.wall_ms) / sweeps_cast,
        math.nan,
        sum(trace.cast.cpu_ms) / sweeps_cast,
        trace.sweeps,
        f"{lid.rings}x{lid.horizontal_resolution} in per-step batches, mean; "
        f"{lid.caster_thread_count()} caster threads, cpu ms of the calling one",
    )
    stages = [
        Stage.of(
            f"physics step ({LIDAR_ROBOTS} robots)",
            trace.physics,
            skip=10,
            note=f"dt {cfg.run.physics_dt_s} s; drive + stepSimulation",
        ),
        Stage.of("caster update_dynamic", trace.sync, skip=10, note="robot poses into the caster"),
        Stage.of(
            f"lidar per {cast_label} ({LIDAR_ROBOTS} robots)",
            trace.lidar,
            skip=10,
            note="due columns + rotate + cast + encode",
        ),
        cast_sweep,
        Stage.of(
            f"odom+imu+contacts per step ({LIDAR_ROBOTS})",
            trace.other,
            skip=10,
            note="encoded, not published",
        ),
    ]
    # Physics and sensing run every step; the caster refresh and the cast every N steps
    casts_per_tick = steps_per_tick / every
    tick = [
        (stages[0].wall_ms + stages[4].wall_ms) * steps_per_tick
        + (stages[1].wall_ms + stages[2].wall_ms) * casts_per_tick,
        (stages[0].cpu_ms + stages[4].cpu_ms) * steps_per_tick
        + (stages[1].cpu_ms + stages[2].cpu_ms) * casts_per_tick,
    ]
    stages.append(
        Stage(
            "world server per control tick",
            tick[0],
            math.nan,
            tick[1],
            steps_per_tick,
            f"{steps_per_tick} steps x the rows above; no Zenoh",
        )
    )

    # ICP and mapping of one robot, on its own scans and odometry
    perception, icp, mapping = replay_perception(world, trace)
    if icp.wall_ms:
        stages.append(
            Stage(
                "first scan: ICP + mapping",
                icp.wall_ms[0] + mapping.wall_ms[0],
                math.nan,
                icp.cpu_ms[0] + mapping.cpu_ms[0],
                1,
                "set-up and numba cache loads, once per agent",
            )
        )
    stages.append(
        Stage.of(
            "ICP per scan (KISS-ICP)",
            icp,
            skip=2,
            note=f"voxel {cfg.agent.slam.voxel_size_m} m; a wandering robot's scans (an "
            "exploring robot's fuller local map costs more: bench/bench_contention.py)",
        )
    )
    stages.append(
        Stage.of(
            "mapping per scan", mapping, skip=2, note=f"{cfg.agent.mapping.resolution_m} m cells"
        )
    )

    # Planning: costmap and A* across the world's truth grid
    nav = cfg.agent.nav
    res = cfg.agent.mapping.resolution_m
    truth = truth_grid(world.spec, resolution=res, robot=world.model)
    state = truth.occupied.astype(np.int8)

    def costmap() -> np.ndarray:
        return build_costmap(
            state,
            truth.traversable,
            resolution=res,
            robot_radius=world.model.radius_m + nav.footprint_padding_m,
            inflation_radius=nav.inflation_radius_m,
            cost_scaling=nav.cost_scaling_factor,
            unknown_cost=nav.unknown_cost,
        )

    cost = costmap()
    stages.append(
        Stage.of(
            "costmap build, whole world",
            repeat(costmap, repeats),
            note=f"{cost.shape[1]}x{cost.shape[0]} cells",
        )
    )
    planner = AStarPlanner(
        lethal_threshold=nav.lethal_threshold,
        cost_weight=nav.cost_weight,
        heuristic_weight=nav.heuristic_weight,
        snap_radius_m=nav.snap_radius_m,
    )
    sx, sy = world.starts[0][:2]
    half = LIDAR_WORLD_M / 2 - 1.5

    def plan_once() -> Any:
        return planner.plan(
            cost, origin=truth.origin, resolution=res, start_xy=(sx, sy), goal_xy=(half, half)
        )

    plan = plan_once()  # also the numba warm-up
    note = (
        "no path found"
        if plan is None
        else (f"start to far corner: {plan.length_m:.0f} m, {plan.expanded} cells expanded")
    )
    stages.append(Stage.of("A* across the world", repeat(plan_once, repeats), note=note))

    # Merge: one robot's whole map as a delta, applied by a teammate
    spec = GridSpec.for_world(cfg.world.size_m, resolution_m=res)
    lattice = grid_on_lattice(spec, perception.grid)
    src = MapExchange(robot="r2", grid=spec)
    publish = Timing()
    with publish.time():
        tiles = src.publish_local(lattice) if lattice is not None else []
    delta = src.make_delta("r1", stamp=0.0)
    stages.append(
        Stage.of(
            "map publish (tiles changed)", publish, note=f"{len(tiles)} tiles quantized + zlib"
        )
    )
    if delta is not None:
        merge = repeat(lambda: MapExchange(robot="r1", grid=spec).receive_delta(delta), repeats)
        fresh = repeat(lambda: MapExchange(robot="r1", grid=spec), repeats)
        merge = Timing(
            [a - b for a, b in zip(merge.wall_ms, fresh.wall_ms, strict=True)],
            [a - b for a, b in zip(merge.cpu_ms, fresh.cpu_ms, strict=True)],
        )
        stages.append(
            Stage.of(
                "merge: apply a map delta",
                merge,
                note=f"{len(delta.data)} tiles, {delta.payload_bytes / 1e3:.0f} kB",
            )
        )

    # Codec: one full Scan message
    scan = trace.last_scan
    if scan is not None:
        blob = encode(scan)
        stages.append(
            Stage.of(
                "Scan encode",
                repeat(lambda: encode(scan), repeats * 4),
                note=f"{len(blob) / 1e3:.0f} kB",
            )
        )
        stages.append(
            Stage.of(
                "Scan decode",
                repeat(lambda: decode(blob, Scan), repeats * 4),
                note="zero-copy arrays",
            )
        )
    return stages


# --------------------------------------------------------------------------- 3. team


CLK_TCK = os.sysconf("SC_CLK_TCK")

try:  # optional: /proc is read directly without it
    import psutil
except ImportError:  # pragma: no cover - depends on the environment
    psutil = None


def process_cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) of a process so far; None once it is gone."""
    if psutil is not None:
        try:
            times = psutil.Process(pid).cpu_times()
            return float(times.user + times.system)
        except psutil.Error:
            return None
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()  # after "pid (comm)": state is field 3
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def machine_busy_s() -> tuple[float, float] | None:
    """(busy, total) CPU seconds of the whole machine since boot, from /proc/stat."""
    try:
        values = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    total = sum(values[:8])
    idle = values[3] + (values[4] if len(values) > 4 else 0)
    return (total - idle) / CLK_TCK, total / CLK_TCK


@dataclass
class TeamRun:
    """One real run: its RTF over the measured window, and who used the CPU meanwhile."""

    label: str
    profile: str
    mode: str
    robots: int
    size_m: float
    sim_s: float = 0.0
    wall_s: float = 0.0
    rtf_overall: float = math.nan
    rtf_window: float = math.nan
    intervals: int = 0
    cpu_cores: dict[str, float] = field(default_factory=dict)
    cpu_per_sim_s: dict[str, float] = field(default_factory=dict)
    machine_cores: float = math.nan
    scans_used: float = math.nan
    agent_icp_ms: float = math.nan
    agent_mapping_ms: float = math.nan
    # One agent's ICP and mapping CPU per sim second (the mean): work every scan must have
    agent_slam_cpu_ms: float = math.nan
    # CPU ms per sim second by stage, over the whole run: the world's, an agent's (the mean)
    world_stage_ms: dict[str, float] = field(default_factory=dict)
    agent_stage_ms: dict[str, float] = field(default_factory=dict)
    codes: dict[str, int | None] = field(default_factory=dict)
    record: bool = False  # with ``run --record``'s recorder attached
    recorded: int = 0  # messages in the recording
    record_missing: int = 0  # of the senders' counted streams
    record_mb: float = math.nan

    @property
    def rtf(self) -> float:
        """The windowed median when the window had intervals, else the whole run's."""
        return self.rtf_window if self.intervals else self.rtf_overall

    @property
    def cpu_s(self) -> float:
        """All CPU seconds the team's processes spent per sim second (nan if unmeasured)."""
        return sum(self.cpu_per_sim_s.values()) if self.cpu_per_sim_s else math.nan

    @property
    def floor_cpu_s(self) -> float:
        """CPU seconds per sim second of the work no overhead removal takes away: every
        agent's ICP and mapping, the world's lidar casts and physics steps."""
        world = self.world_stage_ms
        if "lidar" not in world or "physics" not in world:
            return math.nan
        return (self.robots * self.agent_slam_cpu_ms + world["lidar"] + world["physics"]) / 1e3


def team_run(
    *,
    label: str,
    profile: str,
    robots: int,
    size_m: float,
    mode: ClockMode,
    duration_s: float,
    warmup_wall_s: float,
    seed: int,
    out_dir: Path,
    console: Console,
    record: bool = False,
) -> TeamRun:
    """Launch a world and its agents, follow the 1 Hz stats, and measure after start-up;
    with ``record`` the recorder of ``run --record`` runs in this process meanwhile."""
    from usar_swarm.apps.launcher import launch
    from usar_swarm.apps.record.attach import attach
    from usar_swarm.apps.watcher import RunWatcher

    cfg = bench_config(profile, size_m=size_m, robots=robots, seed=seed)
    cfg.run.mode = mode
    cfg.run.duration_s = duration_s
    cfg.run.name = f"bench-{label}-{mode}"
    cfg.run.out_dir = out_dir
    cfg.run.stop_when_done = False  # a team that explored everything must not cut the window
    res = TeamRun(label, profile, mode, robots, size_m, record=record)
    samples: list[tuple[float, float]] = []  # (sim stamp, wall) of each stats message
    cpu0: dict[str, float] = {}
    cpu1: dict[str, float] = {}
    mach0 = mach1 = None
    win0 = win1 = sim0 = sim1 = 0.0

    def measure(watch: RunWatcher) -> None:
        nonlocal cpu0, cpu1, mach0, mach1, win0, win1, sim0, sim1
        s = watch.run.latest
        fresh = s is not None and (not samples or s.wall_s > samples[-1][1])
        if s is not None and fresh and s.state == "running":
            samples.append((s.stamp, s.wall_s))
            # The measured window opens at the first stats after the warm-up
            snap = {c.name: process_cpu_s(c.proc.pid) for c in watch.run.handle.children}
            if not cpu0 and s.wall_s >= warmup_wall_s:
                cpu0 = {k: v for k, v in snap.items() if v is not None}
                mach0, win0, sim0 = machine_busy_s(), time.monotonic(), s.stamp
            elif cpu0:
                cpu1 = {k: v for k, v in snap.items() if v is not None}
                mach1, win1, sim1 = machine_busy_s(), time.monotonic(), s.stamp

    with RunWatcher(launch(cfg), poll_s=0.05) as watch:
        handle = watch.run.handle
        clients = attach(handle, record=record, view=False, console=console)
        with clients as attached:
            outcome = watch.wait(timeout_s=120.0 + duration_s / 0.1, on_poll=measure)
            res.codes = watch.close()
    if attached.check is not None and attached.record_path is not None:
        res.recorded = attached.check.messages
        res.record_missing = attached.check.missing
        res.record_mb = attached.record_path.stat().st_size / 1e6
    if outcome.interrupted:
        raise KeyboardInterrupt

    # RTF per stats interval inside the window, and its median
    window = [(t, w) for t, w in samples if w >= warmup_wall_s]
    pairs = zip(window[:-1], window[1:], strict=True)
    rates = [(t1 - t0) / (w1 - w0) for (t0, w0), (t1, w1) in pairs if w1 > w0]
    res.intervals = len(rates)
    res.rtf_window = statistics.median(rates) if rates else math.nan
    if cpu1 and win1 > win0:
        span = win1 - win0
        res.cpu_cores = {k: (cpu1[k] - cpu0[k]) / span for k in cpu1 if k in cpu0}
        if sim1 > sim0:
            res.cpu_per_sim_s = {k: (cpu1[k] - cpu0[k]) / (sim1 - sim0) for k in cpu1 if k in cpu0}
        if mach0 is not None and mach1 is not None:
            res.machine_cores = (mach1[0] - mach0[0]) / span
    summary_path = handle.run_dir / "summary.json"
    if summary_path.is_file():
        import json

        summary = json.loads(summary_path.read_text())
        res.sim_s = summary.get("sim_time_s") or 0.0
        res.wall_s = summary.get("wall_time_s") or 0.0
        res.rtf_overall = summary.get("rtf") or math.nan
        used, seen, icp, mapping, slam_cpu = 0, 0, [], [], []
        stage_ms: dict[str, list[float]] = {}
        res.world_stage_ms = summary.get("world_cpu_ms_per_sim_s") or {}
        for entry in summary.get("robots", {}).values():
            agent = entry.get("agent") or {}
            slam = agent.get("slam") or {}
            for stage, ms in (agent.get("cpu_ms") or {}).items():
                if res.sim_s > 0:
                    stage_ms.setdefault(stage, []).append(ms / res.sim_s)
            seen += entry.get("scans", 0)
            used += slam.get("scans", 0)
            if slam.get("scans"):
                icp.append(slam["icp_ms_per_scan"])
                mapping.append(slam["mapping_ms_per_scan"])
                if res.sim_s > 0:
                    per_scan = slam["icp_cpu_ms_per_scan"] + slam["mapping_cpu_ms_per_scan"]
                    slam_cpu.append(per_scan * slam["scans"] / res.sim_s)
        res.scans_used = used / seen if seen else math.nan
        res.agent_icp_ms = statistics.median(icp) if icp else math.nan
        res.agent_mapping_ms = statistics.median(mapping) if mapping else math.nan
        res.agent_slam_cpu_ms = statistics.mean(slam_cpu) if slam_cpu else math.nan
        res.agent_stage_ms = {k: statistics.mean(v) for k, v in stage_ms.items()}
    else:
        console.log(f"[red]{label}/{mode}: no summary.json[/red]; see {handle.run_dir}/logs")
    return res


# --------------------------------------------------------------------------- the whole bench


@dataclass(frozen=True)
class TeamCase:
    label: str
    profile: str
    robots: int
    size_m: float
    duration_s: float  # sim seconds of a measured run in lockstep
    fast_s: float  # in fast mode: at least 15 s of wall time after the 5 s warm-up
    quick_s: float  # with --quick: a smoke test of the whole path, start-up dominates


TEAM_CASES = (
    TeamCase("full6", "full", 6, 40.0, 40.0, 40.0, 2.0),
    TeamCase("training4", "training", 4, 30.0, 60.0, 240.0, 3.0),
)


@dataclass
class BenchReport:
    lidar: list[LidarFigures] = field(default_factory=list)
    camera: CameraFigures | None = None
    agreement: float = math.nan
    agreement_rays: int = 0
    stages: list[Stage] = field(default_factory=list)
    teams: list[TeamRun] = field(default_factory=list)
    envs: list[EnvRun] = field(default_factory=list)
    profile: str = "full"
    load_average: tuple[float, float, float] = (math.nan, math.nan, math.nan)

    @property
    def rays_per_core(self) -> float:
        """The fast backend's per-step figure: how the world casts."""
        per = {f.backend: f.step_per_core for f in self.lidar}
        return per.get("embree", max(per.values(), default=math.nan))

    def team(self, label: str, mode: str) -> TeamRun | None:
        for t in self.teams:
            if t.label == label and t.mode == mode and not t.record:
                return t
        return None

    def team_rtf(self, label: str, mode: str = "lockstep") -> float:
        run = self.team(label, mode)
        return math.nan if run is None else run.rtf

    def last_line(self) -> str:
        """The every-scan (lockstep) rates: what a trainer gets."""
        return (
            f"rays_per_core={self.rays_per_core:.0f} rtf_full6={self.team_rtf('full6'):.3g} "
            f"rtf_training4={self.team_rtf('training4'):.3g}"
        )


def run_bench(
    *,
    quick: bool = False,
    skip_team: bool = False,
    profile: str = "full",
    seed: int = 1,
    modes: Sequence[ClockMode] = ("fast", "lockstep"),
    out_dir: Path | None = None,
    env_episodes: int = 5,
    env_worlds: Sequence[str] = ("policy_20x20",),
    console: Console,
) -> BenchReport:
    """Every measurement of the bench; ``quick`` shortens all of them (a smoke test: lockstep
    team runs only, no env episodes)."""
    from world_server.sensors.casters import CASTERS

    report = BenchReport(profile=profile, load_average=os.getloadavg())
    # 1. Lidar throughput, always with the full VLP-16 pattern
    console.log(f"lidar: {sorted(CASTERS)} on a {LIDAR_WORLD_M:.0f} m world, {LIDAR_ROBOTS} robots")
    # One world for both parts: the profile changes sensors and agents, never the world
    cfg = bench_config(profile, size_m=LIDAR_WORLD_M, robots=LIDAR_ROBOTS, seed=seed)
    full = bench_config("full", size_m=LIDAR_WORLD_M, robots=LIDAR_ROBOTS, seed=seed)
    world = BenchWorld(cfg, backends=sorted(CASTERS))
    try:
        world.settle()
        report.lidar, report.agreement, report.agreement_rays = lidar_throughput(
            world,
            lidar=full.sensors.lidar,
            repeats=2 if quick else 5,
            robots=2 if quick else None,
        )
        # The depth camera of the seed profile, cast as the lidar is
        report.camera = camera_throughput(world, repeats=2 if quick else 5)
        # 2. Stages
        report.stages = stage_timings(
            world, sim_s=2.0 if quick else 8.0, repeats=3 if quick else 10, console=console
        )
    finally:
        world.close()
    # 3. Team runs, one at a time so that they do not share the cores
    if skip_team:
        return report
    keep = out_dir is not None
    parent = out_dir or Path(tempfile.mkdtemp(prefix="usar-bench-"))
    try:
        for case in TEAM_CASES:
            run_modes: Sequence[ClockMode] = ("lockstep",) if quick else modes
            for mode in run_modes:
                duration = (
                    case.quick_s if quick else (case.fast_s if mode == "fast" else case.duration_s)
                )
                console.log(
                    f"team {case.label}: {case.robots} robots, {case.size_m:.0f} m, "
                    f"{case.profile} profile, {mode}, {duration:.0f} s of sim"
                )
                run = team_run(
                    label=case.label,
                    profile=case.profile,
                    robots=case.robots,
                    size_m=case.size_m,
                    mode=mode,
                    duration_s=duration,
                    warmup_wall_s=1.0 if quick else 5.0,
                    seed=seed,
                    out_dir=parent,
                    console=console,
                )
                report.teams.append(run)
                console.log(f"  rtf {run.rtf:.3g} (whole run {run.rtf_overall:.3g})")
        if not quick:
            # The cost of `run --record` on the heaviest case, right after the same run bare
            case = TEAM_CASES[0]
            console.log(f"team {case.label}: fast, with the recorder of run --record")
            run = team_run(
                label=case.label,
                profile=case.profile,
                robots=case.robots,
                size_m=case.size_m,
                mode="fast",
                duration_s=case.fast_s,
                warmup_wall_s=5.0,
                seed=seed,
                out_dir=parent,
                console=console,
                record=True,
            )
            report.teams.append(run)
            console.log(
                f"  rtf {run.rtf:.3g} (whole run {run.rtf_overall:.3g}); recorded "
                f"{run.recorded} messages, {run.record_mb:.0f} MB, {run.record_missing} missing"
            )
        # 4. The env, as a trainer drives it
        if not quick and env_episodes > 0:
            report.envs = env_runs(
                env_worlds, episodes=env_episodes, out_dir=parent, console=console
            )
    finally:
        if not keep:
            shutil.rmtree(parent, ignore_errors=True)
    return report


def env_runs(
    worlds: Sequence[str], *, episodes: int, out_dir: Path, console: Console
) -> list[EnvRun]:
    """The PettingZoo env's throughput in each world, one after the other."""
    from usar_swarm.apps.env_bench import env_throughput

    out: list[EnvRun] = []
    for world in worlds:
        console.log(
            f"env {world}: 3 robots, training profile, {episodes} episodes, first candidate"
        )
        run = env_throughput(world, episodes=episodes, out_dir=out_dir)
        out.append(run)
        console.log(
            f"  {run.episodes_per_hour:.0f} episodes/h, {run.decisions_per_s:.2f} decisions/s"
        )
    return out


# --------------------------------------------------------------------------- output


def _f(x: float, fmt: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def render(report: BenchReport, out: Console) -> None:
    """The tables; the caller prints ``report.last_line()`` after them."""
    load = ", ".join(f"{v:.1f}" for v in report.load_average)
    out.print(f"machine: {os.cpu_count()} cores, load average {load} when the bench started")
    t = Table(title="Lidar casters (M rays/s; per core = per CPU second of the casting thread)")
    for col in (
        "backend",
        "per-step batch",
        "per core, step",
        "per core, sweep",
        "wall, step",
        "wall, sweep",
        "sync ms",
        "static resync ms",
        "update_dynamic ms",
    ):
        t.add_column(col, justify="right" if col != "backend" else "left")
    for f in report.lidar:
        t.add_row(
            f.backend,
            f"{f.rays_per_step_batch} rays",
            _f(f.step_per_core / 1e6),
            _f(f.sweep_per_core / 1e6),
            _f(f.step_per_wall / 1e6),
            _f(f.sweep_per_wall / 1e6),
            _f(f.sync_ms, ".0f"),
            _f(f.resync_ms, ".0f"),
            _f(f.update_dynamic_ms, ".3f"),
        )
    out.print(t)
    out.print(
        f"backends agree within {AGREE_TOLERANCE_M * 100:.0f} cm on "
        f"{report.agreement:.5f} of {report.agreement_rays} rays "
        f"(agreement={report.agreement:.5f})"
    )

    if report.camera is not None:
        c = report.camera
        t = Table(title="Depth camera (embree, profile seed; per core = per CPU second)")
        for col in ("image", "cameras a cast", "images/s per core", "M rays/s per core",
                    "images/s wall", "valid pixels"):  # fmt: skip
            t.add_column(col, justify="right")
        t.add_row(
            f"{c.width} x {c.height}",
            str(c.cameras),
            _f(c.images_per_core, ".0f"),
            _f(c.rays_per_core / 1e6),
            _f(c.images_per_wall, ".0f"),
            f"{c.valid_share:.1%}",
        )
        out.print(t)

    t = Table(title=f"Stages, in this process (profile {report.profile})")
    for col in ("stage", "ms median", "ms p90", "cpu ms", "n", "note"):
        t.add_column(col, justify="left" if col in ("stage", "note") else "right")
    for s in report.stages:
        t.add_row(
            s.name, _f(s.wall_ms, ".3f"), _f(s.p90_ms, ".3f"), _f(s.cpu_ms, ".3f"), str(s.n), s.note
        )
    out.print(t)

    if not report.teams:
        out.print("team runs skipped (--skip-team): rtf_full6 and rtf_training4 are nan")
        return
    t = Table(
        title="Team real-time factor, every process on this machine (the last line: lockstep, "
        "every scan used; fast skips the scans the agents cannot keep up with)"
    )
    for col in (
        "case",
        "mode",
        "rtf (window median)",
        "rtf whole run",
        "intervals",
        "sim s",
        "wall s",
        "scans used",
        "agent ICP ms",
        "agent map ms",
        "exit",
    ):
        t.add_column(col, justify="left" if col in ("case", "mode") else "right")
    for r in report.teams:
        failed = {k: v for k, v in r.codes.items() if v not in (0, None)}
        t.add_row(
            f"{r.label} ({r.robots} x {r.size_m:.0f} m, {r.profile})"
            + (f" +record: {r.recorded} msgs, {r.record_missing} missing" if r.record else ""),
            r.mode,
            _f(r.rtf_window, ".3g"),
            _f(r.rtf_overall, ".3g"),
            str(r.intervals),
            _f(r.sim_s, ".1f"),
            _f(r.wall_s, ".1f"),
            _f(r.scans_used * 100, ".0f") + " %",
            _f(r.agent_icp_ms, ".1f"),
            _f(r.agent_mapping_ms, ".1f"),
            "ok" if not failed else str(failed),
        )
    out.print(t)

    t = Table(
        title="CPU over the measured window: cores in use (1.00 = one core of "
        f"{os.cpu_count()}) and CPU seconds per simulated second"
    )
    for col in (
        "case",
        "mode",
        "world",
        "agents (each)",
        "agents total",
        "others",
        "world s/sim s",
        "agent s/sim s",
        "cores for rtf 1",
    ):
        t.add_column(col, justify="left" if col in ("case", "mode") else "right")
    for r in report.teams:
        agents = [v for k, v in r.cpu_cores.items() if k != "world"]
        ours = sum(r.cpu_cores.values())
        others = r.machine_cores - ours if not math.isnan(r.machine_cores) else math.nan
        per_sim = [v for k, v in r.cpu_per_sim_s.items() if k != "world"]
        t.add_row(
            r.label + (" +record" if r.record else ""),
            r.mode,
            _f(r.cpu_cores.get("world", math.nan)),
            " ".join(f"{v:.2f}" for v in agents) or "-",
            _f(sum(agents)),
            _f(others),
            _f(r.cpu_per_sim_s.get("world", math.nan)),
            _f(statistics.mean(per_sim)) if per_sim else "-",
            _f(r.cpu_s),
        )
    out.print(t)
    out.print(
        "others = the rest of the machine (other users, this bench's watcher); "
        "cores for rtf 1 = all CPU seconds the team spends per simulated second"
    )
    out.print(every_scan_line(report))
    render_stage_cpu(report.teams, out)
    render_floor(report.teams, out)
    if report.envs:
        render_envs(report.envs, out)


def every_scan_line(report: BenchReport) -> str:
    """The every-scan rates and, beside them, fast mode's with the share of scans it used."""
    parts = []
    for label in dict.fromkeys(t.label for t in report.teams):
        lock, fast = report.team(label, "lockstep"), report.team(label, "fast")
        text = f"{label}: every scan {_f(lock.rtf, '.3g') if lock else '-'}"
        if fast is not None:
            text += f", fast {_f(fast.rtf, '.3g')} ({_f(fast.scans_used * 100, '.0f')} % of scans)"
        parts.append(text)
    return "rtf " + "; ".join(parts)


AGENT_STAGES = ("dispatch", "perception", "comm", "behaviour", "publish")


def render_stage_cpu(teams: Sequence[TeamRun], out: Console) -> None:
    """CPU ms per sim second by stage, the world's and one agent's, of each lockstep run."""
    runs = [r for r in teams if r.mode == "lockstep" and (r.world_stage_ms or r.agent_stage_ms)]
    if not runs:
        return
    t = Table(
        title="CPU by stage, lockstep, ms per simulated second (main threads; the world's "
        "stages, then one agent's, the mean over the team)"
    )
    t.add_column("stage", justify="left")
    for r in runs:
        t.add_column(r.label, justify="right")
    world_stages = sorted({k for r in runs for k in r.world_stage_ms if k != "total"})
    world_stages.sort(key=lambda k: -max(r.world_stage_ms.get(k, 0.0) for r in runs))
    for stage in [*world_stages, "total"]:
        t.add_row(
            f"world {stage}", *(_f(r.world_stage_ms.get(stage, math.nan), ".1f") for r in runs)
        )
    for stage in AGENT_STAGES:
        t.add_row(
            f"agent {stage}", *(_f(r.agent_stage_ms.get(stage, math.nan), ".1f") for r in runs)
        )
    t.add_row(
        "agent total",
        *(
            _f(sum(r.agent_stage_ms.values()) if r.agent_stage_ms else math.nan, ".1f")
            for r in runs
        ),
    )
    out.print(t)


def render_floor(teams: Sequence[TeamRun], out: Console) -> None:
    """How fast each lockstep team could run on this machine's cores: with all it spends now,
    and with only the work every scan must have (ICP, mapping, lidar casts, physics)."""
    runs = [r for r in teams if r.mode == "lockstep" and not math.isnan(r.floor_cpu_s)]
    if not runs:
        return
    cores = os.cpu_count() or 1
    t = Table(
        title=f"RTF at most on {cores} cores, lockstep: all CPU seconds per simulated second, "
        "and the floor (every agent's ICP and mapping, the world's lidar and physics)"
    )
    for col in ("case", "CPU s/sim s", "rtf at most", "floor CPU s/sim s", "floor rtf",
                "ICP + mapping, one agent ms/sim s"):  # fmt: skip
        t.add_column(col, justify="left" if col == "case" else "right")
    for r in runs:
        t.add_row(
            r.label,
            _f(r.cpu_s),
            _f(cores / r.cpu_s, ".3g") if r.cpu_s > 0 else "-",
            _f(r.floor_cpu_s),
            _f(cores / r.floor_cpu_s, ".3g") if r.floor_cpu_s > 0 else "-",
            _f(r.agent_slam_cpu_ms, ".1f"),
        )
    out.print(t)


def render_envs(envs: Sequence[EnvRun], out: Console) -> None:
    t = Table(
        title="PettingZoo env, lockstep (every scan), the first candidate as the policy; "
        "the window holds every reset after the launch"
    )
    cols = ("world", "robots", "profile", "episodes", "reached target", "sim s / episode",
            "decisions", "episodes/h", "decisions/s", "reset s (median)", "launch s")  # fmt: skip
    for col in cols:
        t.add_column(col, justify="left" if col in ("world", "profile") else "right")
    for e in envs:
        t.add_row(
            e.world,
            str(e.robots),
            e.profile,
            str(e.episodes),
            str(e.terminated),
            _f(e.sim_s / e.episodes if e.episodes else math.nan, ".1f"),
            str(e.decisions),
            _f(e.episodes_per_hour, ".0f"),
            _f(e.decisions_per_s, ".2f"),
            _f(statistics.median(e.reset_s) if e.reset_s else math.nan, ".2f"),
            _f(e.startup_s, ".1f"),
        )
    out.print(t)
