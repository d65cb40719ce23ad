"""The robot agent process: a thin shell that moves messages between Zenoh and the pipeline.

All callbacks push into one FIFO queue and the main thread does all the work, in arrival
order: Zenoh delivers one session's messages in order, so the scan of a tick is processed
before that tick's clock, which is what makes lockstep runs reproducible.
"""

from __future__ import annotations

import queue
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import zenoh

from robot_agent.behaviours import Observation, make_behaviour
from usar_swarm import keys
from usar_swarm.codec import DropCounter, decode, encode
from usar_swarm.config import Config, robot_model
from usar_swarm.messages import Clock, CmdVel, Odom, Scan, Status
from usar_swarm.transport import reliable


@dataclass
class AgentStats:
    ticks: int = 0
    scans: int = 0
    late_scans: int = 0


class Agent:
    def __init__(
        self,
        config: Config,
        *,
        world: str,
        name: str,
        session: zenoh.Session,
        behaviour: str | None = None,
        silence_timeout_s: float = 30.0,
    ) -> None:
        self.cfg = config
        self.world = world
        self.name = name
        self.session = session
        self.model = robot_model(config)
        self.silence_timeout_s = silence_timeout_s
        self.drops = DropCounter()
        self.stats = AgentStats()
        self.scan: Scan | None = None
        self.odom: Odom | None = None
        self.teleop: CmdVel | None = None
        self.now = 0.0
        seed = (config.run.seed * 7919 + zlib.crc32(name.encode())) & 0xFFFFFFFF
        self.behaviour_name = behaviour or config.agent.behaviour
        self.behaviour = make_behaviour(
            self.behaviour_name, cfg=config.agent.wander, model=self.model, seed=seed
        )
        self.inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self.pub_cmd = reliable(session, keys.robot(world, name, "cmd_vel"))
        self.pub_status = session.declare_publisher(keys.robot(world, name, "status"))
        self._subs = [
            session.declare_subscriber(keys.robot(world, name, topic), self._enqueue)
            for topic in ("scan", "odom", "teleop")
        ] + [session.declare_subscriber(keys.clock(world), self._enqueue)]
        self._token = session.liveliness().declare_token(keys.alive(world, name))
        self._next_status = 0.0

    def _enqueue(self, sample: zenoh.Sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

    def run(self) -> int:
        """Serve ticks until the world says the run is over; 0 on a clean end."""
        while True:
            try:
                key, payload = self.inbox.get(timeout=self.silence_timeout_s)
            except queue.Empty:
                print(f"{self.name}: world silent for {self.silence_timeout_s} s, exiting")
                return 4
            topic = key.rsplit("/", 1)[-1]
            if topic == "scan":
                msg = decode(payload, Scan, self.drops)
                if msg is not None and msg.robot == self.name:
                    self.scan = msg
                    self.stats.scans += 1
            elif topic == "odom":
                self.odom = decode(payload, Odom, self.drops) or self.odom
            elif topic == "teleop":
                self.teleop = decode(payload, CmdVel, self.drops) or self.teleop
            elif topic == "clock":
                clock = decode(payload, Clock, self.drops)
                if clock is None:
                    continue
                if not clock.running:
                    self._publish_status("done")
                    return 0
                self._on_tick(clock)

    def _on_tick(self, clock: Clock) -> None:
        self.now = clock.stamp
        expected = clock.scan_seq.get(self.name, 0) if isinstance(clock.scan_seq, dict) else 0
        if self.scan is not None and self.scan.seq < expected:
            self.stats.late_scans += 1
        v, w = self.behaviour.step(Observation(clock.stamp, self.scan, self.odom, self.teleop))
        self.pub_cmd.put(encode(CmdVel(self.name, clock.stamp, clock.tick, v, w)))
        self.stats.ticks += 1
        if clock.stamp >= self._next_status:
            self._next_status = clock.stamp + 1.0 / self.cfg.agent.status_rate_hz
            self._publish_status("running")

    def _publish_status(self, state: str) -> None:
        detail = {
            "behaviour": self.behaviour_name,
            "ticks": self.stats.ticks,
            "scans": self.stats.scans,
            "late_scans": self.stats.late_scans,
            "dropped": self.drops.as_dict(),
        }
        self.pub_status.put(encode(Status(self.name, self.now, state, detail)))

    def close(self) -> None:
        self._token.undeclare()
        for sub in self._subs:
            sub.undeclare()


def fetch_config(session: zenoh.Session, world: str, *, timeout_s: float) -> Config:
    """Ask the world server for its effective config (it answers on ``usar/<w>/config``)."""
    from usar_swarm.config import config_from_yaml_text

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in session.get(keys.config(world), timeout=2.0):
            if reply.ok is not None:
                return config_from_yaml_text(reply.ok.payload.to_bytes().decode(),
                                             label=f"world {world} config")
        time.sleep(0.2)
    raise TimeoutError(f"world {world!r} did not answer its config query in {timeout_s} s")


def main(
    *, world: str, name: str, session: zenoh.Session, config: Config | None,
    behaviour: str | None, run_dir: Path | None, startup_timeout_s: float = 60.0,
) -> int:
    config = config or fetch_config(session, world, timeout_s=startup_timeout_s)
    if name not in config.robots.robot_names():
        print(f"robot {name!r} is not in world {world!r} (robots: "
              f"{', '.join(config.robots.robot_names())})")
        return 2
    agent = Agent(config, world=world, name=name, session=session, behaviour=behaviour)
    try:
        return agent.run()
    except KeyboardInterrupt:
        return 0
    finally:
        agent.close()
