"""``nasrem inspect``: attach read-only to a running system and print its records live.

It uses the layout stored in the segment (:meth:`GlobalDataSystem.attach_any`), so it needs no
configuration, and it never takes a writer: the running system cannot tell it is being watched
(readers do not write to shared memory; a read-only mapping could not, anyway).

Without a segment name it watches the only live run, as ``nasrem set`` talks to it; with none or
several live it lists the segments and says how to choose.

:func:`inspect_text` returns one snapshot as text (testable); :func:`inspect_main` prints it once or
refreshes it until Ctrl-C.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

import numpy as np

from nasrem.errors import GdsError
from nasrem.gds.cleanup import list_segments
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.layout import RecordSpec, RingSpec
from nasrem.gds.record import AGE_NEVER_NS
from nasrem.gds.status import Status


def format_duration_ns(ns: int) -> str:
    """``1234567`` -> ``"1.23 ms"``; :data:`AGE_NEVER_NS` -> ``"never"``."""
    if ns == AGE_NEVER_NS:
        return "never"
    a = abs(ns)
    if a < 1_000:
        return f"{ns} ns"
    if a < 1_000_000:
        return f"{ns / 1e3:.1f} µs"
    if a < 1_000_000_000:
        return f"{ns / 1e6:.2f} ms"
    return f"{ns / 1e9:.2f} s"


def _format_leaf(v: np.ndarray) -> str:
    if v.dtype.kind == "S":
        return repr(bytes(v.item()).rstrip(b"\0").decode("utf-8", "replace"))
    if v.ndim == 0:
        item = v.item()
        if isinstance(item, float):
            return f"{item:.6g}"
        return str(item)
    return np.array2string(v, precision=4, suppress_small=True, max_line_width=100, threshold=32, edgeitems=4)


def format_fields(value: np.ndarray, indent: str = "    ", prefix: str = "") -> list[str]:
    """One line per (nested) field of a structured value: ``name = compact value``."""
    names = value.dtype.names or ()
    lines: list[str] = []
    for name in names:
        if not name:
            continue
        v = value[name]
        if v.dtype.names:
            lines.extend(format_fields(v, indent, f"{prefix}{name}."))
            continue
        text = _format_leaf(np.asarray(v))
        text = text.replace("\n", "\n" + indent + " " * (len(prefix) + len(name) + 3))
        lines.append(f"{indent}{prefix}{name} = {text}")
    return lines


def snapshot_text(gds: GlobalDataSystem, now_ns: int | None = None, fields: bool = True) -> str:
    """Every record (status, cycle, age, writer, fields) and ring (head, newest sample) of ``gds``."""
    now = time.monotonic_ns() if now_ns is None else now_ns
    h = gds.header
    alive = "alive" if gds.creator_alive() else "creator gone"
    lines = [
        f"{gds.name}  run {h.run_id}  creator pid {h.creator_pid} ({alive})  layout v{h.layout_version} "
        f"{h.layout_hash[:12]}  {gds.layout.size} bytes"
    ]
    for name in gds.layout.names:
        area = gds.layout.area(name)
        spec = area.spec
        if isinstance(spec, RecordSpec):
            r = gds.reader(name)
            out = r.new_value()
            meta = r.read(out)
            if now_ns is None:  # read after the record: a record published meanwhile is not younger than now
                now = time.monotonic_ns()
            age = AGE_NEVER_NS if meta.seq == 0 else now - meta.t_ns
            flag = "" if meta.consistent else "  (busy: snapshot unavailable)"
            lines.append(
                f"{name}  [{Status.name_of(meta.status)}]  writer {spec.writer}  cycle {meta.cycle}  "
                f"seq {meta.seq}  age {format_duration_ns(age)}{flag}"
            )
            if fields and meta.seq and meta.consistent:
                lines.extend(format_fields(out))
            r.close()
        elif isinstance(spec, RingSpec):
            rr = gds.ring_reader(name, start="oldest")
            buf = rr.new_buffer(1)
            idx = rr.latest(buf)
            lines.append(
                f"{name}  ring  writer {spec.writer}  head {rr.head()}  capacity {spec.capacity}"
                + ("" if idx >= 0 else "  (empty)")
            )
            if fields and idx >= 0:
                lines.append(f"    newest sample #{idx}:")
                lines.extend(format_fields(buf[0], indent="      "))
            rr.close()
    return "\n".join(lines)


def segments_text() -> str:
    """One line per ``/dev/shm/nasrem_*`` segment: run id, creator, whether it is alive, size."""
    segs = list_segments()
    if not segs:
        return "no nasrem segments in /dev/shm"
    lines = []
    for s in segs:
        if s.header is not None:
            created = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(s.header.created_unix_ns / 1e9))
            lines.append(f"{s.name}  creator pid {s.header.creator_pid}  created {created}  {s.size} bytes  {s.reason}")
        else:
            lines.append(f"{s.name}  {s.size} bytes  {s.reason}")
    return "\n".join(lines)


def inspect_text(name: str | None, fields: bool = True) -> str:
    """The text ``nasrem inspect`` prints once: the segment list (``name`` None) or one snapshot."""
    if name is None:
        return segments_text()
    gds = GlobalDataSystem.attach_any(name)
    try:
        return snapshot_text(gds, fields=fields)
    finally:
        gds.close()


def only_live_segment() -> tuple[str | None, str]:
    """(the only live run's segment, "") or (None, why none was picked: no live run, or several)."""
    live = [s.name for s in list_segments() if s.alive]
    if len(live) == 1:
        return live[0], ""
    if not live:
        return None, "no live run (start one with 'nasrem run CONFIG')"
    return None, f"{len(live)} runs are live: choose one with 'nasrem inspect SEGMENT'"


def inspect_main(name: str | None, once: bool = False, interval_s: float = 0.5, out: TextIO | None = None) -> int:
    """Print the records of segment ``name`` (default: the only live run's) once or every ``interval_s``
    [s]; without a name and without exactly one live run, the segment list and how to choose.

    Returns an exit code: 0 on Ctrl-C or when the run ends (or for the list of several runs), 1 if the
    segment cannot be attached or no run is live (as ``nasrem set`` and ``nasrem stop``).
    """
    stream = sys.stdout if out is None else out
    if name is None:
        name, why = only_live_segment()
        if name is None:
            print(segments_text(), file=stream)
            print(f"nasrem inspect: {why}", file=stream)
            return 1 if why.startswith("no live run") else 0
    try:
        gds = GlobalDataSystem.attach_any(name)
    except GdsError as exc:
        print(f"nasrem inspect: {exc}", file=stream)
        return 1
    tty = hasattr(stream, "isatty") and stream.isatty()
    try:
        while True:
            text = snapshot_text(gds)
            if tty and not once:
                stream.write("\x1b[H\x1b[2J")
            print(text, file=stream, flush=True)
            if once:
                return 0
            if not gds.creator_alive():
                print(f"run ended (creator pid {gds.header.creator_pid} is gone)", file=stream)
                return 0
            if not tty:
                print("-" * 40, file=stream)
            time.sleep(interval_s)
    except KeyboardInterrupt:
        return 0
    finally:
        gds.close()
