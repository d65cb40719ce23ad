"""Watch launched runs to their end, then tear them down.

Every application that launches a world (``usar-swarm run``, ``run --worlds K``, the bench, the
evaluations, the experiment runner, the policy env) drives it the same way: wait while the
world server runs, follow its 1 Hz stats, notice a child that exits with an error, ask the
world to stop when the caller is done with it (or at a wall-time limit, or on Ctrl-C), and tear
every process group down however the wait ended. :class:`RunWatcher` is that loop::

    with RunWatcher(launch(config)) as watch:
        outcome = watch.wait(timeout_s=600, on_poll=show_progress)
    codes = watch.codes

Contract:

- ``wait`` returns once every watched world server has exited; a wait with a timeout asks the
  worlds to stop when it runs out and returns at most ``stop_grace_s`` later, whether or not
  they obeyed. Ctrl-C asks the worlds to stop, gives them ``interrupt_grace_s`` to write their
  results and returns with ``outcome.interrupted`` set; it never leaves the wait unbounded.
- ``close`` (also on leaving the ``with`` block) stops whatever still runs with the launcher's
  SIGINT, SIGTERM, SIGKILL sequence on each child's process group and reaps the groups, so no
  process outlives it; it is idempotent and returns the exit codes.
- An agent whose process exits with a non-zero code (or a signal) while its world runs is
  started again, at most ``RunHandle.restart_max`` (``run.restart.max_per_robot``) times, and
  the world is told on ``ctl/process``; a Ctrl-C that came while the run was being launched
  makes ``wait`` stop the run at once, as one under way.
- A *dead* child is one that exited with a non-zero code while its run was being watched (the
  world server, or an agent past its restarts); ``RunWatcher.check`` raises
  :class:`ChildExited` naming it. A world server that died gives its agents a moment to
  write their maps before the teardown.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, TracebackType

import zenoh

from usar_swarm.apps.launcher import (
    Child,
    RunHandle,
    StatsWatcher,
    WorldsHandle,
    restart_child,
    sigint_deferred,
    teardown,
    teardown_worlds,
)
from usar_swarm.base.messages import WorldStats

POLL_S = 0.25


class ChildExited(RuntimeError):
    """A process of a watched run exited with an error; the message names it and its logs."""


@dataclass
class WatchedRun:
    """One launched world with its agents, as the watcher sees it."""

    handle: RunHandle
    stats: StatsWatcher | None = None
    dead: list[str] = field(default_factory=list)  # children that exited with an error
    dead_at: float | None = None  # monotonic time the first of them was seen
    stop_reason: str | None = None  # the stop this watcher asked for, if any
    restarts: list[tuple[str, int]] = field(default_factory=list)  # (agent, exit code) restarted

    @property
    def world(self) -> str:
        return self.handle.world

    @property
    def run_dir(self) -> Path:
        return self.handle.run_dir

    @property
    def latest(self) -> WorldStats | None:
        """The world's latest stats message, if any arrived."""
        return self.stats.latest if self.stats is not None else None

    @property
    def server_exited(self) -> bool:
        return self.handle.server.proc.poll() is not None

    def server_alive(self) -> bool:
        return not self.server_exited

    @property
    def dead_agents(self) -> list[str]:
        return [name for name in self.dead if name != self.handle.server.name]

    def request_stop(self, reason: str, *, again: bool = False) -> None:
        """Ask the world to stop (once, or ``again``: a world still starting may not have
        heard the first ask); the first reason is the one kept."""
        if (self.stop_reason is not None and not again) or self.server_exited:
            return
        self.stop_reason = self.stop_reason or reason
        if self.stats is not None:
            self.stats.request_stop(self.stop_reason)

    def poll(self) -> None:
        """Restart the agents that died (within ``run.restart.max_per_robot``), and note the
        children that have exited with an error since the last look."""
        for child in list(self.handle.children):
            code = child.proc.poll()
            if child.name in self.dead or code in (None, 0):
                continue
            if self._may_restart(child):
                self._restart(child, code)
                continue
            if self.stats is not None and child is not self.handle.server:
                self.stats.report_process(child.name, "died", code=code)
                if self.handle.restart_max and child.restarts >= self.handle.restart_max:
                    self.stats.report_process(child.name, "given_up", code=code)
            self.dead.append(child.name)
        if self.dead and self.dead_at is None:
            self.dead_at = time.monotonic()

    def _may_restart(self, child: Child) -> bool:
        """An agent, within its restarts, while its world runs (not yet done, no stop
        asked)."""
        return (
            child is not self.handle.server
            and child.restarts < self.handle.restart_max
            and not self.server_exited
            and self.stop_reason is None
            and (self.latest is None or self.latest.state != "done")
        )

    def _restart(self, child: Child, code: int) -> None:
        new = restart_child(self.handle, child)
        self.restarts.append((child.name, code))
        if self.stats is not None:
            self.stats.report_process(child.name, "died", code=code)
            self.stats.report_process(new.name, "restarted", code=None)


@dataclass(frozen=True)
class WatchOutcome:
    """How a wait ended: every world exited (both flags false), or not."""

    interrupted: bool = False  # Ctrl-C (or SIGTERM through the CLI)
    timed_out: bool = False  # the wait's timeout ran out and a stop was asked


class RunWatcher:
    """Watches a launched run (``launch``) or K side-by-side worlds (``launch_worlds``).

    ``session``: follow the stats (and send stops) on an open Zenoh session, kept open on
    close; by default each run opens its own, and K worlds use their shared router.
    ``stats=False`` follows no stats and can send no stop (for callers that only need the
    processes watched and torn down). ``stop_on_crash``: a run whose agent dies is asked to
    stop, and counts as ended ``crash_grace_s`` later even if its world has not obeyed (an
    agent that is gone leaves a lockstep world waiting for its answers).
    """

    def __init__(
        self,
        handle: RunHandle | WorldsHandle,
        *,
        session: zenoh.Session | None = None,
        stats: bool = True,
        stop_on_crash: bool = False,
        crash_grace_s: float = 20.0,
        poll_s: float = POLL_S,
    ) -> None:
        self.handle = handle
        self.stop_on_crash = stop_on_crash
        self.crash_grace_s = crash_grace_s
        self.poll_s = poll_s
        self.codes: dict[str, int | None] | None = None
        handles = handle.runs if isinstance(handle, WorldsHandle) else [handle]
        if session is None and isinstance(handle, WorldsHandle):
            session = handle.router
        self.runs = [WatchedRun(h) for h in handles]
        # A Ctrl-C while the stats sessions open is kept for ``wait``, which stops the run as
        # it stops one under way
        with sigint_deferred() as asked:
            try:
                if stats:
                    for run in self.runs:
                        run.stats = StatsWatcher(
                            run.handle.endpoint,
                            run.world,
                            session=session,
                            login=run.handle.login(),
                            router_alive=run.server_alive,
                        )
            except BaseException:
                self.close()
                raise
        self.interrupted_early = bool(asked)

    def __enter__(self) -> RunWatcher:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ looking

    @property
    def run(self) -> WatchedRun:
        """The one run of a single launch (the first world of K)."""
        return self.runs[0]

    def ended(self, run: WatchedRun) -> bool:
        """Its world server has exited, or has not obeyed the stop asked after a crash."""
        if run.server_exited:
            return True
        return (
            self.stop_on_crash
            and run.dead_at is not None
            and time.monotonic() - run.dead_at > self.crash_grace_s
        )

    def poll(self) -> bool:
        """One look at every run (see ``stop_on_crash``); True once all have ended."""
        for run in self.runs:
            run.poll()
            if self.stop_on_crash and run.dead_agents:
                run.request_stop(f"agent {run.dead_agents[0]} exited")
        return all(self.ended(run) for run in self.runs)

    def check(self) -> None:
        """Raise :class:`ChildExited` if a child has died (or the world server has exited)."""
        for run in self.runs:
            run.poll()
            server = run.handle.server
            if run.dead_agents:
                child = next(c for c in run.handle.children if c.name == run.dead_agents[0])
                raise ChildExited(
                    f"agent {child.name} exited ({child.proc.returncode}); see {run.run_dir}/logs"
                )
            if run.server_exited:
                raise ChildExited(
                    f"the world server exited ({server.proc.returncode}); see {run.run_dir}/logs"
                )

    def request_stop(self, reason: str) -> None:
        """Ask every world that still runs to stop."""
        for run in self.runs:
            run.request_stop(reason)

    # ------------------------------------------------------------------ waiting

    def wait(
        self,
        *,
        timeout_s: float | None = None,
        on_poll: Callable[[RunWatcher], str | None] | None = None,
        on_interrupt: Callable[[], None] | None = None,
        stop_grace_s: float = 30.0,
        interrupt_grace_s: float = 15.0,
        lost_world_grace_s: float = 10.0,
    ) -> WatchOutcome:
        """Poll every ``poll_s`` until every world has ended (see the module's contract).

        ``on_poll(watcher)`` runs after each look (progress, measurements); a string it returns
        is the reason of a stop to ask. ``on_interrupt`` runs first on Ctrl-C. A world server
        that died gives its agents ``lost_world_grace_s`` to write their maps."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        give_up: float | None = None
        try:
            if self.interrupted_early or any(run.handle.interrupted for run in self.runs):
                raise KeyboardInterrupt  # a Ctrl-C came during the launch
            while not self.poll():
                if on_poll is not None:
                    reason = on_poll(self)
                    if reason:
                        self.request_stop(reason)
                now = time.monotonic()
                if give_up is None and deadline is not None and now > deadline:
                    self.request_stop("wall-time limit")
                    give_up = now + stop_grace_s
                if give_up is not None and now > give_up:
                    return WatchOutcome(timed_out=True)
                time.sleep(self.poll_s)
            self._let_agents_save(lost_world_grace_s)
        except KeyboardInterrupt:
            if on_interrupt is not None:
                on_interrupt()
            with _interrupts_shielded(on_interrupt):
                self.request_stop("ctrl-c")
                self._wait_servers(interrupt_grace_s)
            return WatchOutcome(interrupted=True, timed_out=give_up is not None)
        return WatchOutcome(timed_out=give_up is not None)

    def _let_agents_save(self, timeout_s: float) -> None:
        """A world server that died leaves its agents to notice (its liveliness token goes)
        and write their maps: they get ``timeout_s`` to exit by themselves."""
        lost = [r for r in self.runs if r.server_exited and r.handle.server.proc.returncode != 0]
        deadline = time.monotonic() + timeout_s
        for run in lost:
            for child in run.handle.children:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))

    def _wait_servers(self, timeout_s: float) -> None:
        """Wait for the world servers to exit, asking again each second (a world still being
        built subscribes to its stops only once it is); while a world has not been heard from
        yet (it is being built) the wait goes on up to four times as long."""
        start = time.monotonic()
        next_ask = start + 1.0

        def waiting() -> bool:
            if all(run.server_exited for run in self.runs):
                return False
            elapsed = time.monotonic() - start
            building = any(run.latest is None and not run.server_exited for run in self.runs)
            return elapsed < timeout_s or (building and elapsed < 4 * timeout_s)

        while waiting():
            if time.monotonic() >= next_ask:
                next_ask += 1.0
                for run in self.runs:
                    run.request_stop("ctrl-c", again=True)
            time.sleep(0.1)

    # ------------------------------------------------------------------ teardown

    def close(self, *, grace_s: float = 10.0) -> dict[str, int | None]:
        """Stop every process that still runs and reap its group; the exit codes by name
        (``<world>/<process>`` for K worlds). Idempotent."""
        if self.codes is not None:
            return self.codes
        with _interrupts_shielded(None):
            try:
                for run in self.runs:
                    if run.stats is not None:
                        run.stats.close()
            finally:
                if isinstance(self.handle, WorldsHandle):
                    self.codes = teardown_worlds(self.handle, grace_s=grace_s)
                else:
                    self.codes = teardown(self.handle, grace_s=grace_s)
        return self.codes


@contextlib.contextmanager
def _interrupts_shielded(on_interrupt: Callable[[], None] | None) -> Iterator[None]:
    """Ctrl-C within the block does not cut it short: the stop already under way (worlds
    writing their results, a bounded wait, the teardown) is what every further Ctrl-C asks
    for too, so it only says so again. The main thread's handler is restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def again(signum: int, frame: FrameType | None) -> None:
        if on_interrupt is not None:
            on_interrupt()

    previous = signal.signal(signal.SIGINT, again)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
