"""A real simulator and autopilot for synchronous tests (the ``realtime_stack`` fixture).

:class:`LiveStack` is :class:`sitl.stack.StackThread` (the children's event loop in a
background thread) with what the ground-station and MAVProxy tests read from it: the port
the autopilot sends to, ``--connect`` arguments for ``python -m gcs``, its flight log,
and the port its own GCS link listens on.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from support import free_udp_port

from mavlink_dialect.tlog import read_tlog
from sitl import stack as sitl_stack


class LiveStack(sitl_stack.StackThread):
    """The stack, its GCS port and its flight log; :meth:`close` may be called twice."""

    def __init__(self, log_dir: Path | None = None, *, lockstep: bool = False,
                 gcs_port: int | None = None, **stack_kwargs: Any) -> None:
        self.closed = False
        self.log_dir = log_dir
        self.gcs_port = free_udp_port() if gcs_port is None else gcs_port
        super().__init__(gcs_port=self.gcs_port, lockstep=lockstep,
                         log_dir=None if log_dir is None else str(log_dir), **stack_kwargs)

    @property
    def connect(self) -> list[str]:
        """``--connect`` and ``--timeout`` for a ``python -m gcs`` subcommand."""
        return ["--connect", f"udp:127.0.0.1:{self.gcs_port}", "--timeout", "10"]

    def log_path(self) -> Path:
        """The autopilot's one flight log."""
        assert self.log_dir is not None, "started without a log_dir"
        logs = sorted(self.log_dir.glob("*.tlog"))
        assert len(logs) == 1, logs
        return logs[0]

    def log(self) -> list[Any]:
        """The autopilot's flight log so far (flushed every 0.1 s; a cut last record is ok)."""
        time.sleep(0.25)
        return list(read_tlog(self.log_path()))

    def gcs_local_port(self) -> int:
        """The autopilot's own GCS-link port (from its 'listening' line)."""
        assert self.stack.autopilot is not None
        for line in list(self.stack.autopilot.tail):
            match = re.search(r"gcs udp [\d.]+:(\d+)", line)
            if match:
                return int(match.group(1))
        raise AssertionError("no 'gcs udp' in the autopilot's first line")

    def close(self) -> None:
        """Stop the children and the loop (once)."""
        if not self.closed:
            self.closed = True
            super().close()
