"""``nasrem run ... --record PATH``: the run's native recording, written by the supervisor as it runs.

It reads the history rings with readers of its own (from their oldest sample, so nothing before the
first poll is lost) and writes them into the Arrow file of :mod:`nasrem.interfaces.recording`, off the
servo chain: disk is touched only in the supervisor's process. Lost samples (the rings lapped the
reader) are counted and reported with the rows written.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.ring import RingReader
from nasrem.initial import with_start_configuration
from nasrem.interfaces.recording import STREAMS, RecordingWriter

READ_CHUNK = 4096


def _jsonable(cfg: dict[str, Any]) -> dict[str, Any]:
    """The configuration as JSON can hold it (tuples as lists, numpy numbers as Python ones)."""
    return json.loads(json.dumps(cfg, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


class RunRecorder:
    """The recording of one run (module docstring). :meth:`attach` once the segment exists,
    :meth:`drain` at every poll, :meth:`close` at the end (it returns the summary's ``recording``)."""

    def __init__(self, path: str | Path, cfg: dict[str, Any]) -> None:
        self.path = Path(path)
        self.cfg = with_start_configuration(cfg)
        self.writer: RecordingWriter | None = None
        self.readers: dict[str, RingReader] = {}
        self.lost = {s: 0 for s in STREAMS}

    def attach(self, gds: GlobalDataSystem) -> None:
        dtypes = {}
        for stream, (ring, _) in STREAMS.items():
            self.readers[stream] = gds.ring_reader(ring, start="oldest")
            dtypes[stream] = gds.layout.ring(ring).dtype
        meta = {
            "config": _jsonable(self.cfg),
            "robot": str(self.cfg["robot"]) if not isinstance(self.cfg["robot"], dict) else self.cfg["robot"],
            "dof": self.cfg["dof"],
            "rate_hz": self.cfg["servo"]["rate_hz"],
            "clock": self.cfg["clock"],
            "run_id": gds.run_id,
            "python": platform.python_version(),
        }
        self.writer = RecordingWriter(self.path, dtypes, meta)
        self._bufs = {s: r.new_buffer(READ_CHUNK) for s, r in self.readers.items()}

    def drain(self) -> None:
        """Everything new in the rings into the file (the rows every stream has passed)."""
        if self.writer is None:
            return
        for stream, reader in self.readers.items():
            buf = self._bufs[stream]
            while True:
                n, lost = reader.read_new(buf)
                self.lost[stream] += lost
                if n:
                    self.writer.add(stream, buf[:n])
                if n < len(buf):
                    break
        self.writer.flush()

    def close(self, servo_cycles: int) -> dict[str, Any]:
        """Finish the file; what the summary says about it (rows against the servo cycles)."""
        if self.writer is None:
            return {"path": str(self.path), "rows": 0, "written": False}
        self.drain()
        self.writer.close()
        w = self.writer
        return {
            "path": str(self.path),
            "written": True,
            "rows": w.rows,
            "samples": dict(w.samples),
            "servo_cycles": servo_cycles,
            "lost": dict(self.lost),
            "lossless": not any(self.lost.values()) and w.samples["servo"] == servo_cycles,
            "bytes": self.path.stat().st_size,
        }
