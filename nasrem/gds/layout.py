"""The declared layout of the global data system: typed records and ring buffers, and where they live.

A :class:`Layout` is the typed contract every process of a run agrees on: each record is a numpy
structured dtype with exactly one writer process, each ring buffer a dtype, a capacity and one writer.
The layout computes the byte offset of every area in the shared segment (64-byte aligned, so no two
areas share a cache line), the total segment size, and a stable hash (sha256 over names, dtype
descriptions, capacities and writers; documentation strings do not count) that attaching processes
compare with the one in the segment header. The layout is also stored as JSON inside the segment, so
a tool can attach without knowing the configuration (:meth:`GlobalDataSystem.attach_any`).

Segment map (offsets in bytes)::

    0                 header (HEADER_SIZE bytes: magic, versions, layout hash, run id, creator, ...)
    HEADER_SIZE       layout JSON (utf-8)
    data_offset       record areas, then ring areas, each 64-byte aligned:
                        record: 64-byte control block (seq, waiters, cycle, t_ns, status, writer pid)
                                + payload (dtype.itemsize bytes)
                        ring:   64-byte control block (head, waiters, claim, writer pid, capacity)
                                + capacity * dtype.itemsize bytes of slots
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.lib import format as npformat

from nasrem.errors import GdsError

#: Alignment of every area in the segment [bytes]: one x86-64 cache line.
ALIGN = 64
#: Size of the segment header [bytes]; the layout JSON starts right after it.
HEADER_SIZE = 512
#: Size of the control block in front of each record payload or ring slot array [bytes].
CONTROL_SIZE = 64
#: Largest payload of one record or one ring slot [bytes]. Copies stay well below glibc's
#: non-temporal-store threshold, whose stores would escape x86-64 store ordering (see record.py).
MAX_ITEM_BYTES = 256 * 1024

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_PROCESS_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")


def align(n: int, to: int = ALIGN) -> int:
    """``n`` rounded up to a multiple of ``to``."""
    return (n + to - 1) // to * to


def _check_common(kind: str, name: str, dtype: Any, writer: str) -> np.dtype:
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise GdsError(f"{kind} name {name!r} is not a dotted identifier like 'sp.joint_state'")
    try:
        dt = np.dtype(dtype)
    except TypeError as exc:
        raise GdsError(f"{kind} {name!r}: dtype {dtype!r} is not a numpy dtype ({exc})") from exc
    if dt.names is None:
        raise GdsError(f"{kind} {name!r}: dtype {dt} must be a structured dtype (named fields)")
    if dt.hasobject:
        raise GdsError(f"{kind} {name!r}: dtype {dt} holds Python objects, which cannot be shared")
    if dt.itemsize == 0 or dt.itemsize > MAX_ITEM_BYTES:
        raise GdsError(f"{kind} {name!r}: item size {dt.itemsize} bytes is outside 1..{MAX_ITEM_BYTES} bytes")
    if not isinstance(writer, str) or not _PROCESS_RE.match(writer):
        raise GdsError(f"{kind} {name!r}: writer {writer!r} is not a process name")
    return dt


@dataclass(frozen=True)
class RecordSpec:
    """One record: a structured value with one writer process.

    Attributes:
        name: dotted name, e.g. ``"sp.joint_state"``.
        dtype: numpy structured dtype of the value (fixed size, no objects).
        writer: name of the only process allowed to publish it.
        doc: what it holds, with units; shown by ``nasrem inspect``; not part of the layout hash.
    """

    name: str
    dtype: np.dtype
    writer: str
    doc: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "dtype", _check_common("record", self.name, self.dtype, self.writer))


@dataclass(frozen=True)
class RingSpec:
    """One history ring buffer: ``capacity`` samples of ``dtype``, appended by one writer at full rate.

    Attributes:
        name: dotted name, e.g. ``"hw.samples"``.
        dtype: numpy structured dtype of one sample.
        capacity: number of samples kept; a reader more than ``capacity`` samples behind loses the
            oldest ones and is told how many.
        writer: name of the only process allowed to append.
        doc: what a sample holds, with units; not part of the layout hash.
    """

    name: str
    dtype: np.dtype
    capacity: int
    writer: str
    doc: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "dtype", _check_common("ring", self.name, self.dtype, self.writer))
        if isinstance(self.capacity, bool) or not isinstance(self.capacity, int | np.integer):
            raise GdsError(f"ring {self.name!r}: capacity {self.capacity!r} is not an integer")
        if not 1 <= int(self.capacity) <= 1 << 31:
            raise GdsError(f"ring {self.name!r}: capacity {self.capacity} is outside 1..2**31")
        if int(self.capacity) * self.dtype.itemsize > 1 << 34:
            raise GdsError(f"ring {self.name!r}: {self.capacity} samples of {self.dtype.itemsize} B is too big")
        object.__setattr__(self, "capacity", int(self.capacity))


def _descr_to_json(dt: np.dtype) -> Any:
    return json.loads(json.dumps(npformat.dtype_to_descr(dt)))


def _descr_from_json(obj: Any) -> Any:
    """Turn the JSON form of a dtype description (lists) back into numpy's (tuples)."""
    if isinstance(obj, str):
        return obj
    out: list[tuple[Any, ...]] = []
    for entry in obj:
        name = entry[0] if isinstance(entry[0], str) else tuple(entry[0])
        fmt = _descr_from_json(entry[1])
        if len(entry) == 3:
            out.append((name, fmt, tuple(entry[2])))
        else:
            out.append((name, fmt))
    return out


def dtype_from_json(obj: Any) -> np.dtype:
    """Rebuild a dtype stored by :meth:`Layout.to_json` (raises :class:`GdsError` on garbage)."""
    try:
        return np.dtype(npformat.descr_to_dtype(_descr_from_json(obj)))
    except (TypeError, ValueError, IndexError, KeyError) as exc:
        raise GdsError(f"stored dtype description {obj!r} is invalid ({exc})") from exc


@dataclass(frozen=True)
class Area:
    """Where one record or ring lives in the segment: ``offset`` of its control block [bytes]."""

    name: str
    kind: str  # "record" or "ring"
    offset: int
    size: int
    spec: RecordSpec | RingSpec

    @property
    def payload_offset(self) -> int:
        """Offset of the payload (record) or of slot 0 (ring) [bytes]."""
        return self.offset + CONTROL_SIZE


@dataclass(frozen=True)
class Layout:
    """The records and rings of one run, their offsets, total size and hash.

    Args:
        records: the record specs; names must be unique across records and rings.
        rings: the ring buffer specs.
        version: layout version, bumped by hand when the meaning of a record changes without its
            dtype changing; attaching with a different version fails.
    """

    records: Sequence[RecordSpec] = ()
    rings: Sequence[RingSpec] = ()
    version: int = 1
    _areas: dict[str, Area] = field(init=False, repr=False, compare=False)
    _json: str = field(init=False, repr=False, compare=False)
    _hash: str = field(init=False, repr=False, compare=False)
    _data_offset: int = field(init=False, repr=False, compare=False)
    _size: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        records = tuple(self.records)
        rings = tuple(self.rings)
        for spec in records:
            if not isinstance(spec, RecordSpec):
                raise GdsError(f"layout records must be RecordSpec, got {spec!r}")
        for rspec in rings:
            if not isinstance(rspec, RingSpec):
                raise GdsError(f"layout rings must be RingSpec, got {rspec!r}")
        if isinstance(self.version, bool) or not isinstance(self.version, int) or self.version < 0:
            raise GdsError(f"layout version {self.version!r} is not a non-negative integer")
        seen: set[str] = set()
        every: list[RecordSpec | RingSpec] = [*records, *rings]
        for s in every:
            if s.name in seen:
                raise GdsError(f"layout declares {s.name!r} twice (record and ring names share one space)")
            seen.add(s.name)
        object.__setattr__(self, "records", records)
        object.__setattr__(self, "rings", rings)

        described: dict[str, Any] = {
            "version": self.version,
            "records": [
                {"name": s.name, "dtype": _descr_to_json(s.dtype), "writer": s.writer, "doc": s.doc} for s in records
            ],
            "rings": [
                {
                    "name": s.name,
                    "dtype": _descr_to_json(s.dtype),
                    "capacity": s.capacity,
                    "writer": s.writer,
                    "doc": s.doc,
                }
                for s in rings
            ],
        }
        hashed = {
            "records": [[r["name"], r["dtype"], r["writer"]] for r in described["records"]],
            "rings": [[r["name"], r["dtype"], r["capacity"], r["writer"]] for r in described["rings"]],
        }
        canonical = json.dumps(hashed, sort_keys=True, separators=(",", ":"))
        text = json.dumps(described, sort_keys=True, separators=(",", ":"))
        object.__setattr__(self, "_hash", hashlib.sha256(canonical.encode()).hexdigest())
        object.__setattr__(self, "_json", text)

        offset = align(HEADER_SIZE + len(text.encode()))
        object.__setattr__(self, "_data_offset", offset)
        areas: dict[str, Area] = {}
        for s in records:
            size = CONTROL_SIZE + align(s.dtype.itemsize)
            areas[s.name] = Area(s.name, "record", offset, size, s)
            offset += size
        for r in rings:
            size = CONTROL_SIZE + align(r.capacity * r.dtype.itemsize)
            areas[r.name] = Area(r.name, "ring", offset, size, r)
            offset += size
        object.__setattr__(self, "_areas", areas)
        object.__setattr__(self, "_size", offset)

    # -- queries -----------------------------------------------------------------------------------
    @property
    def hash(self) -> str:
        """sha256 (hex) of names, dtype descriptions, capacities and writers."""
        return self._hash

    @property
    def size(self) -> int:
        """Total segment size [bytes]."""
        return self._size

    @property
    def data_offset(self) -> int:
        """Offset of the first record area [bytes]."""
        return self._data_offset

    @property
    def names(self) -> list[str]:
        """Names of all records then all rings, in declaration order."""
        return list(self._areas)

    def to_json(self) -> str:
        """The layout as compact JSON (stored in the segment after the header)."""
        return self._json

    @classmethod
    def from_json(cls, text: str | bytes) -> Layout:
        """Rebuild a layout from :meth:`to_json` output (raises :class:`GdsError` on garbage)."""
        try:
            obj = json.loads(text)
            records = [
                RecordSpec(r["name"], dtype_from_json(r["dtype"]), r["writer"], r.get("doc", ""))
                for r in obj["records"]
            ]
            rings = [
                RingSpec(r["name"], dtype_from_json(r["dtype"]), r["capacity"], r["writer"], r.get("doc", ""))
                for r in obj["rings"]
            ]
            return cls(records=records, rings=rings, version=obj["version"])
        except (ValueError, KeyError, TypeError) as exc:
            raise GdsError(f"stored layout description is invalid ({exc})") from exc

    def area(self, name: str) -> Area:
        """The area of record or ring ``name`` (raises :class:`GdsError` listing the known names)."""
        try:
            return self._areas[name]
        except KeyError:
            raise GdsError(
                f"no record or ring {name!r} in the layout; known: {', '.join(self._areas) or '(none)'}"
            ) from None

    def record(self, name: str) -> RecordSpec:
        """The spec of record ``name`` (raises :class:`GdsError` if it is not a record)."""
        a = self.area(name)
        if not isinstance(a.spec, RecordSpec):
            raise GdsError(f"{name!r} is a ring buffer, not a record")
        return a.spec

    def ring(self, name: str) -> RingSpec:
        """The spec of ring ``name`` (raises :class:`GdsError` if it is not a ring)."""
        a = self.area(name)
        if not isinstance(a.spec, RingSpec):
            raise GdsError(f"{name!r} is a record, not a ring buffer")
        return a.spec

    def has(self, name: str) -> bool:
        """Whether a record or ring named ``name`` is declared."""
        return name in self._areas

    def written_by(self, process: str) -> list[str]:
        """Names of the records and rings whose declared writer is ``process``."""
        return [n for n, a in self._areas.items() if a.spec.writer == process]

    def with_records(self, extra: Iterable[RecordSpec]) -> Layout:
        """A new layout with ``extra`` records appended (those already declared, by name, are skipped
        if identical; a different declaration under the same name raises :class:`GdsError`)."""
        records = list(self.records)
        for spec in extra:
            if spec.name in self._areas:
                existing = self._areas[spec.name].spec
                if existing != spec:
                    raise GdsError(f"record {spec.name!r} is already declared differently in the layout")
                continue
            records.append(spec)
        return Layout(records=records, rings=self.rings, version=self.version)

    def with_rings(self, extra: Iterable[RingSpec]) -> Layout:
        """A new layout with ``extra`` rings appended (a name already declared raises :class:`GdsError`)."""
        for spec in extra:
            if spec.name in self._areas:
                raise GdsError(f"ring {spec.name!r} is already declared in the layout")
        return Layout(records=self.records, rings=[*self.rings, *extra], version=self.version)
