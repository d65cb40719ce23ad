"""What a usar-swarm world needs from a Ray cluster: its CPUs, and Ray settings for busy hosts.

Shared by the experiment's trial tasks (``usar-swarm experiment --ray``) and the RLlib
example's env runners: both launch a whole world (a world server and one agent per robot) from
inside a Ray worker, so both reserve the world's CPUs and both need the world's processes to
run at the priority they would have without Ray.

Ray's defaults assume hosts with CPU to spare. On a host whose cores are shared with other
work (a load average of 10 to 40 on 2 cores here), three of them break a run:

- Ray starts its workers at ``nice 15`` (``worker_niceness``), and a world launched from a
  worker inherits it: its processes then get a few percent of a core beside other work, and
  a lockstep world waits out its agents' timeouts. ``0`` gives them the share they have
  without Ray.
- The head's GCS marks a node dead after 5 health checks missed by 10 s each, a raylet gives
  up on the GCS after 60 s, a new worker process has 60 s to register, the dashboard agent
  30 s: under load each is reached without anything being wrong.
- A node that really died still refuses connections at once, so with a longer per-check
  timeout and a higher failure threshold it is still found dead within about 30 s.

``RAY_ENV`` holds these as Ray's ``RAY_<setting>`` environment variables, which every Ray
process reads when it starts: export them before ``ray start`` on each host and in the
driver's shell (docs/ray.md); ``connect`` applies them (without overriding what is set) to a
driver and to a new local cluster it starts.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from typing import Any

RAY_EXTRA_HINT = "needs Ray: pip install 'usar-swarm[ray]'"

RAY_ENV: dict[str, str] = {
    "RAY_worker_niceness": "0",
    "RAY_health_check_timeout_ms": "30000",
    "RAY_health_check_failure_threshold": "10",
    "RAY_gcs_rpc_server_reconnect_timeout_s": "600",
    "RAY_worker_register_timeout_seconds": "600",
    "RAY_agent_register_timeout_ms": "300000",
    "RAY_gcs_server_request_timeout_seconds": "300",
    "RAY_py_gcs_connect_timeout_s": "300",
}

# CPUs one process of a world (the world server or a robot agent) keeps busy, by profile: the
# training profile's light lidar and coarse maps keep a process at about half a core
CPUS_PER_PROCESS = {"training": 0.5}
DEFAULT_CPUS_PER_PROCESS = 1.0


def world_cpus(robots: int, profile: str | None) -> float:
    """The CPUs a world of ``robots`` takes: its world server and one agent per robot."""
    per = CPUS_PER_PROCESS.get(profile or "", DEFAULT_CPUS_PER_PROCESS)
    return (1 + robots) * per


def apply_env(environ: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """``RAY_ENV`` into ``environ`` (default ``os.environ``), keeping values already set."""
    env = os.environ if environ is None else environ
    for key, value in RAY_ENV.items():
        env.setdefault(key, value)
    return env


def connect(address: str | None, **init_kwargs: Any) -> Any:
    """``ray.init(address)`` with ``RAY_ENV`` applied first; the ``ray`` module.

    ``address``: a running cluster (``auto``, ``HOST:PORT``), or ``local``/None for a new
    local one (which then starts with ``RAY_ENV`` too)."""
    apply_env()
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"{RAY_EXTRA_HINT} ({exc})") from exc
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False, **init_kwargs)
    return ray
