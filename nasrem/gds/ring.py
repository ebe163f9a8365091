"""History ring buffers: one writer appends full-rate samples, each reader keeps its own cursor.

Control block (64 bytes), then ``capacity`` slots of ``dtype.itemsize`` bytes::

    offset 0   head       int64   samples committed so far (monotonic; sample i lives in slot i % capacity)
    offset 8   waiters    uint32  readers blocked in wait_new (futex.py)
    offset 12  scratch    uint32  dummy futex word for the kernel's atomic add
    offset 16  claim      int64   samples started: head + 1 while sample ``head`` is being written
    offset 24  writer_pid int64
    offset 32  capacity   int64   (for tools that attach without the layout)
    offset 40  itemsize   int64

Writer: ``claim = i + 1``; copy sample i into slot ``i % capacity``; ``head = i + 1``.
Reader with cursor ``c`` (the next sample it wants): load ``head``; samples below ``head - capacity``
are gone (counted as lost); copy the rest; then load ``claim``: a sample below ``claim - capacity``
may have been overwritten *while it was copied*, so it is counted as lost too and the copy restarts
after it. A reader therefore never returns a sample that the writer touched during the copy, and
``lost`` counts exactly the samples it will never see. Ordering relies on x86-64 TSO like the
records (see :mod:`nasrem.gds.record`).
"""

from __future__ import annotations

import os
import time

import numpy as np

from nasrem.errors import GdsError
from nasrem.gds import futex
from nasrem.gds.layout import Area, RingSpec
from nasrem.gds.record import ControlBlock, wait_word

_HEAD, _CLAIM, _WRITER_PID, _CAPACITY, _ITEMSIZE = 0, 2, 3, 4, 5


def init_ring_control(buf: memoryview, area: Area) -> None:
    """Write capacity and item size into a fresh ring control block (creator only)."""
    spec = area.spec
    if not isinstance(spec, RingSpec):
        raise GdsError(f"{area.name!r} is not a ring")
    q = buf[area.offset : area.offset + 64].cast("q")
    q[_CAPACITY] = spec.capacity
    q[_ITEMSIZE] = spec.dtype.itemsize
    q.release()


class _RingBase:
    def __init__(self, buf: memoryview, base_addr: int, area: Area) -> None:
        spec = area.spec
        if not isinstance(spec, RingSpec):
            raise GdsError(f"{area.name!r} is not a ring buffer")
        self.name = area.name
        self.spec = spec
        self.dtype = spec.dtype
        self.capacity = spec.capacity
        self._isz = spec.dtype.itemsize
        start = area.payload_offset
        self._slots_mv = buf[start : start + spec.capacity * self._isz]
        self._cb = ControlBlock(buf, base_addr, area.offset)
        self._q = self._cb.q

    def head(self) -> int:
        """Number of samples committed so far (a peek)."""
        return self._q[_HEAD]

    def close(self) -> None:
        """Release the views into the segment."""
        self._slots_mv.release()
        self._cb.release()


class RingWriter(_RingBase):
    """The one writer of a ring: :meth:`append` a sample, or fill :meth:`slot` then :meth:`commit`."""

    def __init__(self, buf: memoryview, base_addr: int, area: Area) -> None:
        super().__init__(buf, base_addr, area)
        self._slots = np.frombuffer(self._slots_mv, dtype=self.dtype, count=self.capacity)
        self._u32 = self._cb.u32
        self._head = int(self._q[_HEAD])
        self._q[_CLAIM] = self._head  # a writer that died mid-append left claim = head + 1
        self._q[_WRITER_PID] = os.getpid()
        self._sample: np.ndarray | None = None
        self._sample_mv: memoryview | None = None
        self._open = False

    def _sample_view(self, sample: np.ndarray) -> memoryview:
        if sample is self._sample and self._sample_mv is not None:
            return self._sample_mv
        if not isinstance(sample, np.ndarray) or sample.dtype != self.dtype or sample.size != 1:
            got = f"{sample.dtype} shape {sample.shape}" if isinstance(sample, np.ndarray) else type(sample)
            raise GdsError(f"ring {self.name!r}: append() needs one {self.dtype} sample, got {got}")
        if not sample.flags.c_contiguous:
            raise GdsError(f"ring {self.name!r}: append() needs a contiguous array")
        self._sample = sample
        self._sample_mv = sample.data.cast("B")
        return self._sample_mv

    def new_sample(self) -> np.ndarray:
        """A zeroed staging sample (shape ``()``) to fill and :meth:`append`."""
        return np.zeros((), dtype=self.dtype)

    def append(self, sample: np.ndarray) -> int:
        """Append one sample (an array of shape ``()`` or ``(1,)``); returns the new head count."""
        src = self._sample_view(sample)
        h = self._head
        i = (h % self.capacity) * self._isz
        q = self._q
        q[_CLAIM] = h + 1
        self._slots_mv[i : i + self._isz] = src
        h += 1
        q[_HEAD] = h
        self._head = h
        futex.full_fence()
        if self._u32[0]:
            futex.wake_all(self._cb.addr)
        return h

    def slot(self) -> np.ndarray:
        """Claim the next slot and return a 0-d view of it in shared memory; then call :meth:`commit`."""
        if self._open:
            raise GdsError(f"ring {self.name!r}: slot() called twice without commit()")
        self._open = True
        self._q[_CLAIM] = self._head + 1
        return self._slots[self._head % self.capacity, ...]

    def commit(self) -> int:
        """Publish the sample written into :meth:`slot`; returns the new head count."""
        if not self._open:
            raise GdsError(f"ring {self.name!r}: commit() without slot()")
        self._open = False
        h = self._head + 1
        self._q[_HEAD] = h
        self._head = h
        futex.full_fence()
        if self._u32[0]:
            futex.wake_all(self._cb.addr)
        return h

    def close(self) -> None:
        """Release the views into the segment."""
        del self._slots
        if self._sample_mv is not None:
            self._sample_mv.release()
        super().close()


class RingReader(_RingBase):
    """A reader with its own cursor.

    Args (through :meth:`GlobalDataSystem.ring_reader`):
        start: ``"now"`` (default: only samples appended after this call), or ``"oldest"`` (everything
            still in the ring; earlier samples are not counted as lost).
    """

    def __init__(self, buf: memoryview, base_addr: int, area: Area, can_block: bool, start: str = "now") -> None:
        super().__init__(buf, base_addr, area)
        h = self._q[_HEAD]
        if start == "now":
            self._cursor = h
        elif start == "oldest":
            self._cursor = max(0, h - self.capacity)
        else:
            raise GdsError(f"ring {self.name!r}: start must be 'now' or 'oldest', got {start!r}")
        self._can_block = can_block and futex.FUTEX_AVAILABLE
        self._ts = futex.Timespec()
        self._out: np.ndarray | None = None
        self._out_mv: memoryview | None = None
        #: Total samples lost by this reader so far.
        self.lost_total = 0

    @property
    def cursor(self) -> int:
        """Index of the next sample this reader will return."""
        return self._cursor

    def available(self) -> int:
        """Samples appended since the cursor (some may already be lost)."""
        return self._q[_HEAD] - self._cursor

    def new_buffer(self, n: int) -> np.ndarray:
        """A zeroed array of ``n`` samples to pass to :meth:`read_new`."""
        return np.zeros(n, dtype=self.dtype)

    def _out_view(self, out: np.ndarray) -> memoryview:
        if out is self._out and self._out_mv is not None:
            return self._out_mv
        if not isinstance(out, np.ndarray) or out.dtype != self.dtype or out.ndim != 1 or out.size == 0:
            got = f"{out.dtype} shape {out.shape}" if isinstance(out, np.ndarray) else type(out).__name__
            raise GdsError(f"ring {self.name!r}: read_new() needs a 1-D array of {self.dtype}, got {got}")
        if not (out.flags.c_contiguous and out.flags.writeable):
            raise GdsError(f"ring {self.name!r}: read_new() needs a writable contiguous array")
        self._out = out
        self._out_mv = out.data.cast("B")
        return self._out_mv

    def read_new(self, out: np.ndarray, max_retries: int = 16) -> tuple[int, int]:
        """Copy up to ``len(out)`` new samples, oldest first, into ``out[:n]``.

        Returns ``(n, lost)``: samples copied, and samples overwritten before this reader could copy
        them (since the previous call). The cursor moves past both.
        """
        dst = self._out_view(out)
        q = self._q
        cap = self.capacity
        isz = self._isz
        slots = self._slots_mv
        c = self._cursor
        lost = 0
        tries = 0
        while True:
            h = q[_HEAD]
            if h - c > cap:
                lost += h - cap - c
                c = h - cap
            n = h - c
            if n > len(out):
                n = len(out)
            if n <= 0:
                break
            i0 = c % cap
            first = cap - i0
            if first >= n:
                dst[0 : n * isz] = slots[i0 * isz : (i0 + n) * isz]
            else:
                dst[0 : first * isz] = slots[i0 * isz : cap * isz]
                dst[first * isz : n * isz] = slots[0 : (n - first) * isz]
            first_valid = q[_CLAIM] - cap
            if c >= first_valid:
                self._cursor = c + n
                self.lost_total += lost
                return n, lost
            # The writer lapped part of what was just copied: those samples are lost; copy again.
            lost += first_valid - c
            c = first_valid
            tries += 1
            if tries >= max_retries:
                n = 0
                break
        self._cursor = c
        self.lost_total += lost
        return 0, lost

    def latest(self, out: np.ndarray) -> int:
        """Copy the newest sample into ``out[0]`` without moving the cursor; returns its index or -1."""
        dst = self._out_view(out)
        q = self._q
        isz = self._isz
        for _ in range(16):
            h = q[_HEAD]
            if h == 0:
                return -1
            i = ((h - 1) % self.capacity) * isz
            dst[0:isz] = self._slots_mv[i : i + isz]
            if h - 1 >= q[_CLAIM] - self.capacity:
                return h - 1
        return -1

    def wait_new(self, timeout_s: float) -> int:
        """Block until a sample past the cursor is committed or ``timeout_s`` passes [s]; returns head."""
        return self.wait_new_until(time.monotonic_ns() + int(timeout_s * 1e9))

    def wait_new_until(self, deadline_ns: int) -> int:
        """Like :meth:`wait_new` with an absolute CLOCK_MONOTONIC deadline [ns]."""
        return wait_word(self._cb, _HEAD, self._cursor, deadline_ns, self._ts, self._can_block, False)

    def close(self) -> None:
        """Release the views into the segment."""
        if self._out_mv is not None:
            self._out_mv.release()
            self._out_mv = None
            self._out = None
        super().close()
