"""Records: one writer publishes a structured value under a seqlock, any number of readers copy it.

Control block of a record (64 bytes, its own cache line), then the payload::

    offset 0   seq        int64   odd while a write is in progress, even when complete; +2 per publish
    offset 8   waiters    uint32  number of readers blocked in wait_newer (futex.py)
    offset 12  scratch    uint32  dummy futex word for the kernel's atomic add
    offset 16  cycle      int64   producer cycle (tick) of the value
    offset 24  t_ns       int64   write time [ns] (CLOCK_MONOTONIC, or the lockstep time given)
    offset 32  status     int64   a :class:`~nasrem.gds.status.Status` code
    offset 40  writer_pid int64   pid of the process holding the writer (0 = none yet)
    offset 64  payload    dtype.itemsize bytes

Seqlock protocol::

    writer: seq = s+1; copy payload; store cycle, t_ns, status; seq = s+2
    reader: s1 = seq; if odd: retry; copy payload and meta; s2 = seq; if s2 != s1: retry

Memory ordering: what this relies on, and where it holds
---------------------------------------------------------
A seqlock needs (1) the writer's stores to become visible in program order (the odd ``seq`` before
the payload, the payload before the even ``seq``) and (2) the reader's loads to be performed in
program order (``seq``, then the payload, then ``seq`` again). Python offers no atomics or fences, so
the stores and loads here are plain ones: a ``memoryview`` item assignment or lookup on an 8-byte
aligned word is a single 8-byte ``mov`` (CPython packs/unpacks native formats with a fixed-size
``memcpy``), and a payload copy is a ``memcpy`` in C. Each is a separate C call from the interpreter,
so no compiler can reorder them across each other; the only question is the CPU.

* **x86-64 (TSO)**: stores are not reordered with other stores, loads are not reordered with other
  loads, so (1) and (2) hold for plain ``mov``s. Two exceptions do not apply here: non-temporal
  stores (glibc's ``memcpy`` uses them only above a threshold of several hundred KiB to MiB; record
  and slot payloads are capped at :data:`~nasrem.gds.layout.MAX_ITEM_BYTES`), and fast-string
  ``rep movsb`` whose stores may be reordered *among themselves* but not past the later store of
  ``seq``. Aligned 8-byte accesses are atomic, so ``seq`` itself is never torn. This is the platform
  the project runs and tests on.
* **aarch64 (weakly ordered)**: neither (1) nor (2) holds for plain loads and stores: the writer
  needs a release store (``stlr``) or ``dmb ishst`` before the final ``seq`` and after the odd one, the
  reader a ``dmb ishld`` (or acquire loads, ``ldar``) after the first and before the second ``seq``
  load. CPython does not emit them: the GIL orders threads of *one* process only (and only
  incidentally, through its own atomics), and a system call is not documented as a barrier there. A
  port must add the barriers in compiled code (a tiny C extension or cffi). Until then readers on
  aarch64 could accept a torn value; :data:`ORDERING_GUARANTEED` is False there.

The wake-up path (:meth:`RecordReader.wait_newer`, ``futex.py``) additionally needs a store→load
barrier on both sides, which is described and provided in :mod:`nasrem.gds.futex`.

Hot paths (:meth:`RecordWriter.publish`, :meth:`RecordReader.read`) allocate nothing that outlives
the call: buffers, views and the metadata object are built once, in the constructors.
"""

from __future__ import annotations

import ctypes
import errno
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from nasrem.errors import GdsError
from nasrem.gds import futex
from nasrem.gds.layout import Area, RecordSpec
from nasrem.gds.status import Status

#: True on x86-64, where plain loads and stores give the seqlock the ordering it needs.
ORDERING_GUARANTEED = platform.machine().lower() in ("x86_64", "amd64")
#: What :meth:`RecordReader.age_ns` returns for a record that has never been published.
AGE_NEVER_NS = sys.maxsize

_SEQ, _CYCLE, _T_NS, _STATUS, _WRITER_PID = 0, 2, 3, 4, 5
_syscall, _NR_FUTEX = futex.raw_futex_call()
_WAKE_BITSET, _WAIT_BITSET, _ALL, _ANY = (
    futex.FUTEX_WAKE_BITSET,
    futex.FUTEX_WAIT_BITSET,
    futex.WAKE_ALL,
    futex.FUTEX_BITSET_MATCH_ANY,
)
_NO_DATA = int(Status.NO_DATA)


class ControlBlock:
    """Typed views of one 64-byte control block (shared by records and rings)."""

    __slots__ = ("addr", "q", "registered", "scratch_addr", "u32", "waiters_addr")

    def __init__(self, buf: memoryview, base_addr: int, offset: int) -> None:
        self.q = buf[offset : offset + 64].cast("q")
        self.u32 = buf[offset + 8 : offset + 16].cast("I")
        self.addr = base_addr + offset
        self.waiters_addr = self.addr + 8
        self.scratch_addr = self.addr + 12
        #: Whether this handle counts itself in ``waiters`` (from its first blocking wait to release).
        self.registered = False

    def register_waiter(self) -> None:
        """Count this handle as a waiter (once; a kernel atomic add, see :mod:`nasrem.gds.futex`)."""
        if not self.registered:
            self.registered = futex.atomic_add(self.scratch_addr, self.waiters_addr, 1)

    def release(self) -> None:
        """Stop counting as a waiter and drop the views (so the mapping can be closed)."""
        if self.registered:
            futex.atomic_add(self.scratch_addr, self.waiters_addr, -1)
            self.registered = False
        self.q.release()
        self.u32.release()


def wait_word(
    cb: ControlBlock,
    index: int,
    threshold: int,
    deadline_ns: int,
    ts: futex.Timespec,
    can_block: bool,
    seqlock: bool,
    bits: int = futex.FUTEX_BITSET_MATCH_ANY,
) -> int:
    """Block until word ``index`` of ``cb`` is > ``threshold`` or the deadline [ns, monotonic].

    With ``seqlock`` the word is a sequence number and odd values (write in progress) do not count.
    ``bits``: the publishes that wake the wait (:func:`~nasrem.gds.futex.cycle_bits`; default: all).
    Returns the last value seen. With ``can_block`` False (read-only mapping or no futex support) it
    polls with short sleeps.
    """
    odd_mask = 1 if seqlock else 0
    q = cb.q
    v = q[index]
    if v > threshold and not v & odd_mask:
        return v
    if not can_block:
        while True:
            if time.monotonic_ns() >= deadline_ns:
                return q[index]
            time.sleep(futex.POLL_INTERVAL_S)
            v = q[index]
            if v > threshold and not v & odd_mask:
                return v
    if not cb.registered:
        cb.register_waiter()
    # futex.wait_until, made here: the wake-up returns through one Python frame less.
    addr = cb.addr + 8 * index
    futex.set_deadline(ts, deadline_ns)
    ts_addr = ctypes.addressof(ts)
    while True:
        v = q[index]
        if v > threshold and not v & odd_mask:
            return v
        if _syscall(_NR_FUTEX, addr, _WAIT_BITSET, v & futex.LOW32, ts_addr, None, bits):
            e = ctypes.get_errno()
            if e == errno.ETIMEDOUT or e == errno.EINTR:
                return q[index]
            if e != errno.EAGAIN:  # an unexpected futex error: degrade to polling rather than spin
                time.sleep(futex.POLL_INTERVAL_S)
                if time.monotonic_ns() >= deadline_ns:
                    return q[index]


class RecordWriter:
    """The one writer of a record. Fill :attr:`value` in place, then :meth:`publish` it.

    Obtain it with :meth:`GlobalDataSystem.writer`, which checks the calling process is the declared
    writer.
    """

    def __init__(self, buf: memoryview, base_addr: int, area: Area) -> None:
        spec = area.spec
        if not isinstance(spec, RecordSpec):
            raise GdsError(f"{area.name!r} is not a record")
        self.name = area.name
        self.spec = spec
        self.dtype = spec.dtype
        self._staging = np.zeros(spec.dtype.itemsize, dtype=np.uint8)
        #: The staging value (shape ``()``): assign fields in place, e.g. ``w.value["q"][:] = q``.
        self.value: np.ndarray = np.ndarray((), dtype=spec.dtype, buffer=self._staging)
        self._src = self._staging.data.cast("B")
        self._dst = buf[area.payload_offset : area.payload_offset + spec.dtype.itemsize]
        self._cb = ControlBlock(buf, base_addr, area.offset)
        self._q = self._cb.q
        self._u32 = self._cb.u32
        self._seq_addr = self._cb.addr
        #: Whether a blocking reader has been seen: from then on every publish wakes (see
        #: :mod:`nasrem.gds.futex`), without the fence and the look at the waiter count.
        self._wakes = False
        s = int(self._q[_SEQ])
        # A writer that died mid-publish left seq odd: stay odd until our first publish completes.
        self._seq = s - (s & 1)
        self._q[_WRITER_PID] = os.getpid()
        #: The clock a publish without ``t_ns`` is stamped with [ns]; the runtime binds it to the node's
        #: clock (the tick's simulated time in lockstep).
        self.stamp: Callable[[], int] = time.monotonic_ns

    @property
    def seq(self) -> int:
        """Sequence number of the last publish (even; 0 = never published)."""
        return self._seq

    def publish(self, cycle: int, status: int = 0, t_ns: int | None = None) -> int:
        """Copy :attr:`value` into shared memory with ``cycle``, ``status`` and write time ``t_ns``.

        Args:
            cycle: producer cycle (tick) the value belongs to.
            status: a :class:`Status` code.
            t_ns: write time [ns]; defaults to :attr:`stamp` (``time.monotonic_ns`` unless the runtime
                bound the node's clock, whose lockstep time makes ages deterministic).

        Returns the new (even) sequence number. Wakes readers blocked in ``wait_newer`` if any.
        """
        q = self._q
        s = self._seq
        q[_SEQ] = s + 1
        self._dst[:] = self._src
        q[_CYCLE] = cycle
        q[_T_NS] = self.stamp() if t_ns is None else t_ns
        q[_STATUS] = status
        s += 2
        q[_SEQ] = s
        self._seq = s
        if not self._wakes:  # until a blocking reader is counted: fence, then look at the count
            futex.full_fence()
            self._wakes = bool(self._u32[0])
        if self._wakes:  # futex.wake_all(addr, futex.cycle_bits(cycle)), made here
            _syscall(
                _NR_FUTEX, self._seq_addr, _WAKE_BITSET, _ALL, None, None, 1 << (cycle % 31) if cycle >= 0 else _ANY
            )
        return s

    def close(self) -> None:
        """Release the views into the segment, and the record: another process may now be its writer
        (a client slot handed on, :mod:`nasrem.interfaces.client_slots`)."""
        if self._q[_WRITER_PID] == os.getpid():
            self._q[_WRITER_PID] = 0
        self._dst.release()
        self._cb.release()


class ReadMeta:
    """Metadata of the last :meth:`RecordReader.read` (one object per reader, updated in place).

    Attributes:
        seq: sequence number of the copied value (even; 0 = never published).
        cycle: producer cycle of the value.
        t_ns: write time [ns].
        status: :class:`Status` code (``NO_DATA`` if never published).
        consistent: False if the retries ran out (the writer held the record too long); ``out`` was
            then left unchanged.
        retries: retries the last read needed.
    """

    __slots__ = ("consistent", "cycle", "retries", "seq", "status", "t_ns")

    def __init__(self) -> None:
        self.seq = 0
        self.cycle = -1
        self.t_ns = 0
        self.status = _NO_DATA
        self.consistent = True
        self.retries = 0

    def __repr__(self) -> str:
        return (
            f"ReadMeta(seq={self.seq}, cycle={self.cycle}, t_ns={self.t_ns}, "
            f"status={Status.name_of(self.status)}, consistent={self.consistent}, retries={self.retries})"
        )


class RecordReader:
    """A reader of one record: consistent snapshots, freshness, and blocking waits for new values.

    Args (through :meth:`GlobalDataSystem.reader`):
        max_retries: reads retried before giving up with ``meta.consistent = False``; after
            ``spin_retries`` of them the reader yields the CPU between tries.
    """

    def __init__(
        self,
        buf: memoryview,
        base_addr: int,
        area: Area,
        can_block: bool,
        max_retries: int = 2000,
        spin_retries: int = 64,
    ) -> None:
        spec = area.spec
        if not isinstance(spec, RecordSpec):
            raise GdsError(f"{area.name!r} is not a record")
        self.name = area.name
        self.spec = spec
        self.dtype = spec.dtype
        self._src = buf[area.payload_offset : area.payload_offset + spec.dtype.itemsize]
        self._scratch = bytearray(spec.dtype.itemsize)
        self._scratch_mv = memoryview(self._scratch)
        self._cb = ControlBlock(buf, base_addr, area.offset)
        self._q = self._cb.q
        self._can_block = can_block and futex.FUTEX_AVAILABLE
        self._ts = futex.Timespec()
        self._max_retries = max_retries
        self._spin_retries = spin_retries
        self._out: np.ndarray | None = None
        self._out_mv: memoryview | None = None
        #: Metadata of the last read, updated in place by every :meth:`read`.
        self.meta = ReadMeta()
        #: The sequence number and producer cycle of the last value a :meth:`read` copied, whichever
        #: ``meta`` it filled (0, -1: none yet): what its node consumed (nasrem.runtime.consumption).
        self.last_seq = 0
        self.last_cycle = -1

    def new_value(self) -> np.ndarray:
        """A zeroed array of the record's dtype and shape ``()``, to pass to :meth:`read`."""
        return np.zeros((), dtype=self.dtype)

    def _out_view(self, out: np.ndarray) -> memoryview:
        if out is self._out and self._out_mv is not None:
            return self._out_mv
        if not isinstance(out, np.ndarray) or out.dtype != self.dtype or out.size != 1:
            got = f"{out.dtype} shape {out.shape}" if isinstance(out, np.ndarray) else type(out).__name__
            raise GdsError(f"record {self.name!r}: read() needs an array of one {self.dtype} value, got {got}")
        if not (out.flags.c_contiguous and out.flags.writeable):
            raise GdsError(f"record {self.name!r}: read() needs a writable contiguous array")
        self._out = out
        self._out_mv = out.data.cast("B")
        return self._out_mv

    def read(self, out: np.ndarray, meta: ReadMeta | None = None) -> ReadMeta:
        """Copy a consistent snapshot of the record into ``out`` (shape ``()`` or ``(1,)``).

        Returns ``meta`` (default: :attr:`meta`) filled with seq, cycle, t_ns, status. If the writer
        keeps the record busy for all ``max_retries`` tries, ``meta.consistent`` is False and ``out``
        keeps its previous content.
        """
        dst = self._out_mv  # the view of the last ``out``, made once
        if out is not self._out or dst is None:
            dst = self._out_view(out)
        m = self.meta if meta is None else meta
        q = self._q
        scratch = self._scratch_mv
        src = self._src
        tries = 0
        while tries < self._max_retries:
            s1 = q[_SEQ]
            if not s1 & 1:
                scratch[:] = src
                cycle = q[_CYCLE]
                t_ns = q[_T_NS]
                status = q[_STATUS]
                if q[_SEQ] == s1:
                    dst[:] = scratch
                    m.seq = s1
                    if s1 == 0:
                        m.cycle = -1
                        m.t_ns = 0
                        m.status = _NO_DATA
                    else:
                        m.cycle = cycle
                        m.t_ns = t_ns
                        m.status = status
                        self.last_seq = s1
                        self.last_cycle = cycle
                    m.consistent = True
                    m.retries = tries
                    return m
            tries += 1
            if tries > self._spin_retries:
                os.sched_yield()
        m.consistent = False
        m.retries = tries
        return m

    def seq(self) -> int:
        """The current sequence number (a cheap peek; odd while a write is in progress)."""
        return self._q[_SEQ]

    def cycle(self) -> int:
        """The producer cycle of the newest value (a peek, not under the seqlock); -1 if never written.

        The cycle word is stored before the final ``seq`` store and after the payload, so seeing a
        cycle means every store the writer made before that publish is visible (x86-64 TSO).
        """
        if self._q[_SEQ] == 0:
            return -1
        return self._q[_CYCLE]

    def t_ns(self) -> int:
        """Write time of the newest value [ns] (a peek); 0 if never written."""
        return self._q[_T_NS]

    def status(self) -> int:
        """Status code of the newest value (a peek); ``NO_DATA`` if never written."""
        if self._q[_SEQ] == 0:
            return _NO_DATA
        return self._q[_STATUS]

    def writer_pid(self) -> int:
        """Pid of the process that last obtained the writer (0 if none yet)."""
        return self._q[_WRITER_PID]

    def age_ns(self, now_ns: int | None = None) -> int:
        """Age of the newest published value [ns] at ``now_ns`` (default: monotonic now).

        Returns :data:`AGE_NEVER_NS` if the record has never been published.
        """
        if self._q[_SEQ] == 0:
            return AGE_NEVER_NS
        return (time.monotonic_ns() if now_ns is None else now_ns) - self._q[_T_NS]

    def wait_newer(self, seq: int, timeout_s: float) -> int:
        """Block until a publish newer than ``seq`` completes, or ``timeout_s`` passes [s].

        Returns the newest complete sequence number seen: ``> seq`` means new data. Returns early (with
        a value ``<= seq``) when a signal interrupts the wait, so the caller can check its stop flag.
        """
        v = wait_word(self._cb, _SEQ, seq, time.monotonic_ns() + int(timeout_s * 1e9), self._ts, self._can_block, True)
        return v - (v & 1)

    def wait_newer_until(self, seq: int, deadline_ns: int) -> int:
        """Like :meth:`wait_newer` with an absolute CLOCK_MONOTONIC deadline [ns]."""
        v = wait_word(self._cb, _SEQ, seq, deadline_ns, self._ts, self._can_block, True)
        return v - (v & 1)

    def wait_cycle_until(self, cycle: int, deadline_ns: int, exact: bool = False) -> int:
        """Block until the published cycle is >= ``cycle`` or the deadline [ns]; returns the cycle seen.

        ``exact``: the producer publishes ``cycle`` itself on its way (its cycles are consecutive on a
        grid that ``cycle`` is on, as a lockstep node's completed ticks): the wait is then woken by that
        publish only, not by every earlier one (a slow node waiting on the servo chain sleeps through
        the ticks in between). Else every publish wakes it to look.
        """
        bits = futex.cycle_bits(cycle) if exact else futex.FUTEX_BITSET_MATCH_ANY
        while True:
            s = self._q[_SEQ]
            c = self.cycle()
            if c >= cycle:
                return c
            if time.monotonic_ns() >= deadline_ns:
                return c
            v = wait_word(self._cb, _SEQ, s - (s & 1), deadline_ns, self._ts, self._can_block, True, bits)
            if v <= s:  # timed out or interrupted
                c = self.cycle()
                return c

    def close(self) -> None:
        """Release the views into the segment."""
        self._src.release()
        if self._out_mv is not None:
            self._out_mv.release()
            self._out_mv = None
            self._out = None
        self._cb.release()


class AnyPublish:
    """A wait for the next publish of any of several records: one ``futex_waitv`` on their sequence
    words (:class:`nasrem.gds.futex.AnyOf`), so a reader can block until "this record, or that one"
    without polling. Needs blocking readers and ``futex_waitv`` (:meth:`available`).

    Use::

        seqs = group.snapshot()          # before checking the condition
        if not condition():
            group.wait_until(seqs, deadline_ns)
    """

    def __init__(self, readers: Sequence[RecordReader]) -> None:
        if not self.available(readers):
            raise GdsError("a wait on several records needs blocking readers and futex_waitv")
        for r in readers:
            r._cb.register_waiter()
        self._q = [r._cb.q for r in readers]
        self._seqs = [0] * len(readers)
        self._any = futex.AnyOf([r._cb.addr for r in readers])

    @staticmethod
    def available(readers: Sequence[RecordReader]) -> bool:
        """Whether these readers can wait together here (writable mappings, ``futex_waitv``)."""
        return futex.FUTEX_WAITV_AVAILABLE and bool(readers) and all(r._can_block for r in readers)

    def snapshot(self) -> list[int]:
        """The records' sequence numbers now (a list reused by every call)."""
        seqs = self._seqs
        for i, q in enumerate(self._q):
            seqs[i] = q[_SEQ]
        return seqs

    def wait_until(self, seqs: list[int], deadline_ns: int) -> None:
        """Block until one record's sequence number differs from ``seqs`` or the deadline [ns]
        (returns early on a signal, too)."""
        self._any.wait_until(seqs, deadline_ns)
