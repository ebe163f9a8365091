"""``nasrem run ... --record PATH``: the run's native recording, written by the supervisor as it runs.

It reads the history rings with readers of its own (from their oldest sample, so nothing before the
first poll is lost) and writes them into the Arrow file of :mod:`nasrem.interfaces.recording`, off the
servo chain: disk is touched only in the supervisor's process. Lost samples (the rings lapped the
reader) are counted and reported with the rows written.
"""

from __future__ import annotations

import json
import platform
from base64 import b64encode
from pathlib import Path
from typing import Any

from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.ring import RingReader
from nasrem.initial import with_start_configuration
from nasrem.interfaces.recording import CONSUMED, STREAMS, RecordingWriter
from nasrem.interfaces.records import INPUT_LOGS
from nasrem.runtime import consumption

READ_CHUNK = 4096
#: The processes that answer nasrem set requests, each on its own ack record.
ACK_OWNERS = ("td", "wm", "op", "l2")


def _jsonable(cfg: dict[str, Any]) -> dict[str, Any]:
    """The configuration as JSON can hold it (tuples as lists, numpy numbers as Python ones)."""
    return json.loads(json.dumps(cfg, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def _text(field: Any) -> str:
    """A fixed-width bytes field as text (its padding dropped)."""
    return bytes(field.item() if hasattr(field, "item") else field).rstrip(b"\0").decode(errors="replace")


class RunRecorder:
    """The recording of one run (module docstring). :meth:`attach` once the segment exists,
    :meth:`drain` at every poll, :meth:`close` at the end (it returns the summary's ``recording``)."""

    def __init__(self, path: str | Path, cfg: dict[str, Any]) -> None:
        self.path = Path(path)
        self.cfg = with_start_configuration(cfg)
        self.writer: RecordingWriter | None = None
        self.readers: dict[str, RingReader] = {}
        self.lost = {s: 0 for s in STREAMS}
        self.lost_inputs = 0

    def attach(self, gds: GlobalDataSystem) -> None:
        # The nasrem set requests (cmd.request) and their answers (the owners' acks, with the tick).
        self._request_reader = gds.reader("cmd.request")
        self._request_value = self._request_reader.new_value()
        self._request_texts: dict[int, tuple[str, str]] = {}
        self._ack_readers = {who: gds.reader(f"{who}.ack") for who in ACK_OWNERS}
        self._ack_values = {who: r.new_value() for who, r in self._ack_readers.items()}
        self._ack_seen = {who: 0 for who in ACK_OWNERS}
        dtypes = {}
        rings = {stream: ring for stream, (ring, _) in STREAMS.items()}
        # the nodes' consumed inputs, where the run logs them (nasrem.runtime.consumption)
        for spec in gds.layout.rings:
            if spec.name.startswith(consumption.PREFIX):
                rings[CONSUMED + spec.name[len(consumption.PREFIX) :]] = spec.name
        for stream, ring in rings.items():
            self.readers[stream] = gds.ring_reader(ring, start="oldest")
            dtypes[stream] = gds.layout.ring(ring).dtype
        self.lost = {s: 0 for s in rings}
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
        self._input_logs = {record: gds.ring_reader(ring, start="oldest") for ring, record in INPUT_LOGS.items()}
        self._bufs = {s: r.new_buffer(READ_CHUNK) for s, r in self.readers.items()}

    def _poll_requests(self) -> None:
        """New requests and answers: each answer with its request's key and value (``nasrem set`` waits
        for the answer before the next request, and the supervisor polls every 50 ms)."""
        assert self.writer is not None
        meta = self._request_reader.read(self._request_value)
        if meta.seq and meta.consistent:
            v = self._request_value
            self._request_texts[int(v["request_id"])] = (_text(v["key"]), _text(v["value"]))
        for who, reader in self._ack_readers.items():
            m = reader.read(self._ack_values[who])
            if not m.seq or not m.consistent or m.seq == self._ack_seen[who]:
                continue
            self._ack_seen[who] = m.seq
            a = self._ack_values[who]
            rid = int(a["request_id"])
            key, value = self._request_texts.get(rid, ("", ""))
            self.writer.add_request(
                int(a["tick"]),
                {"id": rid, "key": key, "value": value, "owner": who, "status": int(a["status"]),
                 "message": _text(a["message"])},
            )  # fmt: skip

    def _poll_inputs(self) -> None:
        """Each input a node took (its change log) with the tick it took it at, its value's bytes."""
        assert self.writer is not None
        for record, reader in self._input_logs.items():
            buf = reader.new_buffer(READ_CHUNK)
            while True:
                n, lost = reader.read_new(buf)
                self.lost_inputs += lost
                for e in buf[:n]:
                    event = {"record": record, "bytes": b64encode(e["value"].tobytes()).decode()}
                    self.writer.add_input(int(e["tick"]), event)
                if n < len(buf):
                    break

    def drain(self) -> None:
        """Everything new in the rings into the file (the rows every stream has passed)."""
        if self.writer is None:
            return
        self._poll_requests()
        self._poll_inputs()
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
            "lost_inputs": self.lost_inputs,
            "late": w.late,
            "lossless": not any(self.lost.values())
            and not self.lost_inputs
            and not w.late
            and w.samples["servo"] == servo_cycles,
            "bytes": self.path.stat().st_size,
        }
