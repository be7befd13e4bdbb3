"""Container health: a node touches a heartbeat file while it is connected; ``commnav health`` checks its age.

Set ``COMMNAV_HEALTH_FILE`` (the Docker image does) and a node or router refreshes the file about once a second from
the moment its Zenoh session is open until it stops. A stale or missing file means "not (yet) healthy": still
waiting for the router, hung, or gone.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

ENV = "COMMNAV_HEALTH_FILE"
PERIOD_S = 1.0


class Heartbeat:
    """Refreshes the heartbeat file (if configured) at most once per ``PERIOD_S``."""

    def __init__(self, path: str | None = None) -> None:
        value = path if path is not None else os.environ.get(ENV)
        self.path = Path(value) if value else None
        self._last = 0.0

    def beat(self) -> None:
        if self.path is None or time.monotonic() - self._last < PERIOD_S:
            return
        self._last = time.monotonic()
        self.path.write_text(f"{time.time():.3f}\n")

    def stop(self) -> None:
        if self.path is not None:
            self.path.unlink(missing_ok=True)


def healthy(path: Path, max_age_s: float) -> bool:
    try:
        return time.time() - path.stat().st_mtime <= max_age_s
    except OSError:
        return False
