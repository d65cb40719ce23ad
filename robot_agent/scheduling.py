"""The agent process's CPU scheduling policy (Linux): SCHED_BATCH where only throughput counts.

On two cores a team's agents take turns; under the default policy an agent woken by a message
cuts into the time slice of the one running, so they switch more often and each refills its
caches more often (``bench/bench_contention.py`` measures what cold caches cost KISS-ICP).
SCHED_BATCH keeps the priority and fairness and drops that wake-up preemption. It needs no
privilege and changes no result: in lockstep every tick waits for every agent.
"""

from __future__ import annotations

import os

__all__ = ["batch_scheduling"]


def batch_scheduling() -> int:
    """SCHED_BATCH for every thread of this process; threads started later inherit it from the
    thread that starts them. How many threads it set (0 where the OS has no SCHED_BATCH)."""
    policy = getattr(os, "SCHED_BATCH", None)
    if policy is None or not os.path.isdir("/proc/self/task"):
        return 0
    done = 0
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setscheduler(int(tid), policy, os.sched_param(0))
        except ProcessLookupError:  # a thread that ended meanwhile
            continue
        except PermissionError:  # a sandbox that denies the call: keep the default policy
            break
        done += 1
    return done
