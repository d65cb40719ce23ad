"""The run's event log: one JSON object per line, each with its sim time."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any


class EventLog:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh = path.open("a", buffering=1)
        self._lock = threading.Lock()
        self._wall0 = time.monotonic()

    def add(self, sim_t: float, event: str, **fields: Any) -> None:
        rec = {
            "t": round(sim_t, 4),
            "wall": round(time.monotonic() - self._wall0, 3),
            "event": event,
            **fields,
        }
        with self._lock:
            if not self._fh.closed:
                self._fh.write(json.dumps(rec) + "\n")

    def close(self) -> None:
        with self._lock:
            self._fh.close()


def read_events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
