"""The bridge beside a run (``nasrem run CONFIG --bridge zenoh``): a process of its own, started once
the run's segment exists, restarted if it dies (it is outside the servo chain: the chain never waits
for it), and stopped with the run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

#: A bridge that keeps dying is given up after this many restarts (the run goes on without it).
MAX_RESTARTS = 3


class BridgeProcess:
    """``nasrem bridge --segment <segment>`` with the run's ``bridge`` section."""

    def __init__(self, segment: str, settings: dict[str, Any], log: Callable[[str], None]) -> None:
        self.segment = segment
        self.settings = settings
        self.log = log
        self.restarts = 0
        self.exits: list[int] = []
        self._proc: subprocess.Popen[bytes] | None = None
        self._t0 = time.monotonic()
        self._start()

    def _start(self) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "nasrem", "bridge", "--segment", self.segment,
             "--settings-json", json.dumps(self.settings)],
        )  # fmt: skip

    def poll(self) -> None:
        """Restart a bridge that ended (at most MAX_RESTARTS times)."""
        if self._proc is None or self._proc.poll() is None:
            return
        code = self._proc.returncode
        self.exits.append(code)
        if self.restarts >= MAX_RESTARTS:
            self.log(f"bridge exited with code {code} {self.restarts + 1} times: the run goes on without it")
            self._proc = None
            return
        self.restarts += 1
        self.log(f"bridge exited with code {code}: restarting it ({self.restarts} of {MAX_RESTARTS})")
        self._start()

    def cpu_s(self) -> float:
        """CPU time [s] the running bridge process has used (user + system; a restarted bridge's
        predecessors are not counted: the summary's restarts says whether there were any)."""
        if self._proc is None or self._proc.poll() is not None:
            return 0.0
        return _process_cpu_s(self._proc.pid)

    def stop(self) -> dict[str, Any]:
        """Stop it; what the summary says of it (with its CPU time against the wall time it ran)."""
        cpu = self.cpu_s()
        wall = time.monotonic() - self._t0
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        return {
            "listen": self.settings["listen"],
            "commands": self.settings["commands"],
            "records": self.settings["records"],
            "restarts": self.restarts,
            "exits": self.exits,
            "cpu_s": round(cpu, 3),
            "wall_s": round(wall, 3),
            "cpu_share": round(cpu / wall, 4) if wall > 0 else None,
        }


def _process_cpu_s(pid: int) -> float:
    """User + system CPU time [s] of process ``pid`` (its threads included), from /proc."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
