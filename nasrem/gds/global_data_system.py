"""The global data system: one shared segment per run, holding every record and ring of the layout.

"All processes communicate through global memory" (NIST TN 1258 §4, fig. 5). The creator (the
supervisor) makes the segment from a :class:`~nasrem.gds.layout.Layout`; every node process attaches
with the same layout under its own process name, and may only write what the layout says it writes.

    gds = GlobalDataSystem.create(layout)                       # owner: unlinks on close / exit
    w = gds.writer("sp.joint_state")                            # in process "sp" (attach(..., "sp"))
    w.value["q"][:] = q; w.publish(cycle=k, status=Status.OK)
    r = gds.reader("sp.joint_state"); out = r.new_value(); meta = r.read(out)
"""

from __future__ import annotations

import contextlib
import os
import re
import time
import weakref
from types import TracebackType

from nasrem.errors import GdsError
from nasrem.gds import cleanup
from nasrem.gds.layout import HEADER_SIZE, Layout
from nasrem.gds.proc import process_alive, process_start_ticks
from nasrem.gds.record import RecordReader, RecordWriter
from nasrem.gds.ring import RingReader, RingWriter, init_ring_control
from nasrem.gds.segment import (
    HEADER_VERSION,
    MAGIC,
    HeaderInfo,
    Segment,
    decode_header,
    encode_header,
    new_run_id,
    normalize_name,
    segment_name,
)

_RUN_ID_RE = re.compile(r"^[A-Za-z0-9_.\-]{1,56}$")


class GlobalDataSystem:
    """An attached (or created) segment plus its layout, seen from one named process.

    Use :meth:`create`, :meth:`attach` or :meth:`attach_any`; close with :meth:`close` or a ``with``
    block. Only the creator unlinks the segment.
    """

    def __init__(self, segment: Segment, layout: Layout, header: HeaderInfo, process: str) -> None:
        self._seg = segment
        self.layout = layout
        self.header = header
        #: Name of the process using this handle (checked against each record's declared writer).
        self.process = process
        self._writers: dict[str, RecordWriter | RingWriter] = {}
        self._readers: weakref.WeakSet[RecordReader | RingReader] = weakref.WeakSet()
        self._closed = False

    # -- construction ------------------------------------------------------------------------------
    @classmethod
    def create(cls, layout: Layout, run_id: str | None = None, process: str = "supervisor") -> GlobalDataSystem:
        """Create the segment ``nasrem_<run_id>`` for ``layout``; this process owns and unlinks it.

        Args:
            layout: the records and rings of the run.
            run_id: unique id (letters, digits, ``_.-``; at most 56 characters); default: pid, time
                and random bits.
            process: name of the creating process (it may write records declared for it).
        """
        run_id = new_run_id() if run_id is None else run_id
        if not _RUN_ID_RE.match(run_id):
            raise GdsError(f"run id {run_id!r} must be 1-56 letters, digits or '_.-'")
        name = segment_name(run_id)
        seg = Segment.create(name, layout.size)
        cleanup.register_owned(name)
        try:
            text = layout.to_json().encode()
            seg.buf[HEADER_SIZE : HEADER_SIZE + len(text)] = text
            for area_name in layout.names:
                area = layout.area(area_name)
                if area.kind == "ring":
                    init_ring_control(seg.buf, area)
            pid = os.getpid()
            info = HeaderInfo(
                name=name,
                header_version=HEADER_VERSION,
                layout_version=layout.version,
                layout_hash=layout.hash,
                run_id=run_id,
                creator_pid=pid,
                creator_start_ticks=process_start_ticks(pid) or 0,
                created_unix_ns=time.time_ns(),
                created_mono_ns=time.monotonic_ns(),
                total_size=layout.size,
                layout_json_size=len(text),
                data_offset=layout.data_offset,
            )
            raw = encode_header(info)
            seg.buf[len(MAGIC) : HEADER_SIZE] = raw[len(MAGIC) :]
            seg.buf[0 : len(MAGIC)] = raw[: len(MAGIC)]  # last: the segment is now valid
        except BaseException:
            seg.unlink()
            cleanup.forget_owned(name)
            seg.close()
            raise
        return cls(seg, layout, info, process)

    @classmethod
    def attach(cls, name: str, layout: Layout, process: str, readonly: bool = False) -> GlobalDataSystem:
        """Attach to segment ``name`` as ``process``, checking it was made for ``layout``.

        Raises :class:`GdsError` if the segment is missing, not initialised, or was created with a
        different layout version or hash (the message names both). Never registers with
        ``resource_tracker``, so exiting never unlinks the segment.
        """
        name = normalize_name(name)
        seg = Segment.open(name, readonly=readonly)
        try:
            header = decode_header(name, seg.buf[:HEADER_SIZE])
            if header.header_version != HEADER_VERSION:
                raise GdsError(
                    f"segment {name!r}: header version {header.header_version}, this nasrem reads {HEADER_VERSION}"
                )
            if header.layout_version != layout.version or header.layout_hash != layout.hash:
                raise GdsError(
                    f"segment {name!r} was created with layout version {header.layout_version} hash "
                    f"{header.layout_hash[:16]}, but process {process!r} expects version {layout.version} "
                    f"hash {layout.hash[:16]} (different configuration or nasrem version?)"
                )
            if seg.size < layout.size:
                raise GdsError(f"segment {name!r} is {seg.size} bytes, layout needs {layout.size}")
        except BaseException:
            seg.close()
            raise
        return cls(seg, layout, header, process)

    @classmethod
    def attach_any(cls, name: str, process: str = "inspect") -> GlobalDataSystem:
        """Attach read-only using the layout stored in the segment itself (for ``nasrem inspect``)."""
        name = normalize_name(name)
        seg = Segment.open(name, readonly=True)
        try:
            header = decode_header(name, seg.buf[:HEADER_SIZE])
            end = HEADER_SIZE + header.layout_json_size
            if header.layout_json_size <= 0 or end > seg.size:
                raise GdsError(f"segment {name!r}: stored layout size {header.layout_json_size} is invalid")
            layout = Layout.from_json(bytes(seg.buf[HEADER_SIZE:end]))
            if layout.hash != header.layout_hash:
                raise GdsError(
                    f"segment {name!r}: stored layout hashes to {layout.hash[:16]}, header says "
                    f"{header.layout_hash[:16]}"
                )
        except BaseException:
            seg.close()
            raise
        return cls(seg, layout, header, process)

    # -- properties --------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        """Segment name (``nasrem_<run_id>``)."""
        return self._seg.name

    @property
    def run_id(self) -> str:
        """The run id."""
        return self.header.run_id

    @property
    def owner(self) -> bool:
        """Whether this handle created the segment (and will unlink it)."""
        return self._seg.owner

    @property
    def readonly(self) -> bool:
        """Whether the mapping is read-only."""
        return self._seg.readonly

    @property
    def path(self) -> str:
        """``/dev/shm/<name>``."""
        return self._seg.path

    def creator_alive(self) -> bool:
        """Whether the creating process is still alive (same pid and start time)."""
        return process_alive(self.header.creator_pid, self.header.creator_start_ticks or None)

    # -- access ------------------------------------------------------------------------------------
    def _check_writer(self, name: str, kind: str, declared: str) -> None:
        if self._closed:
            raise GdsError(f"segment {self.name!r} is closed")
        if declared != self.process:
            raise GdsError(
                f"{kind} {name!r} is written by process {declared!r} only; process {self.process!r} may not write it"
            )
        if self._seg.readonly:
            raise GdsError(f"{kind} {name!r}: segment {self.name!r} is attached read-only")

    def _check_pid(self, name: str, kind: str, pid: int) -> None:
        if pid and pid != os.getpid() and process_alive(pid):
            raise GdsError(f"{kind} {name!r} already has a live writer, pid {pid}; one writer per record")

    def writer(self, name: str) -> RecordWriter:
        """The writer of record ``name``; only the declared writer process may have it."""
        spec = self.layout.record(name)
        self._check_writer(name, "record", spec.writer)
        existing = self._writers.get(name)
        if isinstance(existing, RecordWriter):
            return existing
        area = self.layout.area(name)
        probe = RecordReader(self._seg.buf, self._seg.base_addr, area, can_block=False)
        pid = probe.writer_pid()
        probe.close()
        self._check_pid(name, "record", pid)
        w = RecordWriter(self._seg.buf, self._seg.base_addr, area)
        self._writers[name] = w
        return w

    def reader(self, name: str) -> RecordReader:
        """A new reader of record ``name`` (each reader has its own metadata object)."""
        if self._closed:
            raise GdsError(f"segment {self.name!r} is closed")
        self.layout.record(name)
        r = RecordReader(self._seg.buf, self._seg.base_addr, self.layout.area(name), can_block=not self.readonly)
        self._readers.add(r)
        return r

    def ring_writer(self, name: str) -> RingWriter:
        """The writer of ring ``name``; only the declared writer process may have it."""
        spec = self.layout.ring(name)
        self._check_writer(name, "ring", spec.writer)
        existing = self._writers.get(name)
        if isinstance(existing, RingWriter):
            return existing
        area = self.layout.area(name)
        q = self._seg.buf[area.offset : area.offset + 64].cast("q")
        pid = q[3]
        q.release()
        self._check_pid(name, "ring", pid)
        w = RingWriter(self._seg.buf, self._seg.base_addr, area)
        self._writers[name] = w
        return w

    def ring_reader(self, name: str, start: str = "now") -> RingReader:
        """A new reader of ring ``name`` with its own cursor (``start``: ``"now"`` or ``"oldest"``)."""
        if self._closed:
            raise GdsError(f"segment {self.name!r} is closed")
        self.layout.ring(name)
        r = RingReader(self._seg.buf, self._seg.base_addr, self.layout.area(name), not self.readonly, start)
        self._readers.add(r)
        return r

    # -- teardown ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Release every reader and writer; the creator also unlinks the segment. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for obj in [*self._writers.values(), *self._readers]:
            with contextlib.suppress(BufferError, ValueError):
                obj.close()
        self._writers.clear()
        self._readers.clear()
        if self._seg.owner:
            self._seg.unlink()
            cleanup.forget_owned(self._seg.name)
        self._seg.close()

    def __enter__(self) -> GlobalDataSystem:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        role = "owner" if self.owner else ("read-only" if self.readonly else "attached")
        return f"GlobalDataSystem({self.name!r}, process={self.process!r}, {role}, {self.layout.size} bytes)"
