"""Linux futexes on words of the shared segment (via ``ctypes``), and the one fence the writer needs.

A reader blocks in :func:`wait_until` on the low 32 bits of a record's sequence word (little-endian:
the first 4 bytes of the 64-bit word) until the value changes or an absolute CLOCK_MONOTONIC deadline
passes (``FUTEX_WAIT_BITSET``: the timeout *is* the deadline, no recomputation after an interruption).
The futexes are *shared* (no ``FUTEX_PRIVATE_FLAG``): the kernel keys them by the shared-memory page,
so waiter and waker may map the segment at different addresses in different processes.

Wake-up protocol (per record: a sequence word ``seq`` and a waiter count ``waiters``)::

    waiter                                   writer (publish)
    once: atomic waiters += 1 (kernel op)     seq = new (even)        (plain store)
    loop: s = seq; if newer: break            full fence              (full_fence())
          FUTEX_WAIT(&seq, s, deadline)       if waiters: FUTEX_WAKE(&seq, all)
    at close: atomic waiters -= 1

This is Dekker's pattern: each side stores then loads the other's word, so both need a store→load
barrier, which x86-64's TSO does *not* give for free (a later load may pass an earlier store still in
the store buffer). The waiter's increment is done by the kernel (``FUTEX_WAKE_OP`` with
``FUTEX_OP_ADD``: a ``lock``-prefixed instruction, a full barrier; Python has no atomics of its own).
The writer's barrier is :func:`full_fence`: acquiring and releasing a ``threading.Lock``, which in
CPython 3.11 on glibc is ``sem_trywait``/``sem_post``, i.e. ``lock cmpxchg``/``lock xadd`` on x86-64
(full barriers there). That is an implementation detail we rely on and document; on aarch64 those are
acquire/release atomics that do not order an earlier plain store before a later plain load, so a
waiter could miss a wake-up there and would only notice at its deadline (it never blocks past it).
Counting waiters keeps publishing cheap: the wake system call (~1.5 µs through ``ctypes`` here) is
made only for records that have a blocking reader. A reader counts itself from its first blocking wait
until it is closed, not around each wait: each ``ctypes`` system call costs 1.5-2 µs, and taking two of
them out of every wait takes them off the hand-off latency. A reader killed without closing leaves
the count too high, which only costs needless wake calls.
"""

from __future__ import annotations

import ctypes
import errno
import platform
import threading
import time

_SYS_FUTEX = {"x86_64": 202, "amd64": 202, "aarch64": 98, "arm64": 98}.get(platform.machine().lower())

FUTEX_WAIT_BITSET = 9
FUTEX_WAKE = 1
FUTEX_WAKE_OP = 5
FUTEX_BITSET_MATCH_ANY = 0xFFFFFFFF
_FUTEX_OP_ADD = 1
_INT_MAX = 0x7FFFFFFF
#: The first 4 bytes of a little-endian 64-bit counter are its low 32 bits: the futex word.
LOW32 = 0xFFFFFFFF


class Timespec(ctypes.Structure):
    """``struct timespec`` (seconds, nanoseconds); one per waiter, reused for every wait."""

    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(None, use_errno=True)
_syscall = _libc.syscall
_syscall.restype = ctypes.c_long
_syscall.argtypes = [
    ctypes.c_long,
    ctypes.c_void_p,
    ctypes.c_int,
    ctypes.c_uint32,
    ctypes.c_void_p,
    ctypes.c_void_p,
    ctypes.c_uint32,
]


def _probe() -> bool:
    if _SYS_FUTEX is None:
        return False
    word = ctypes.c_uint32(0)
    try:
        r = _syscall(_SYS_FUTEX, ctypes.addressof(word), FUTEX_WAKE, 1, None, None, 0)
    except (OSError, AttributeError):
        return False
    return r >= 0


#: Whether futexes work here; without them waits poll with short sleeps.
FUTEX_AVAILABLE = _probe()
#: Poll interval used when futexes are unavailable or the mapping is read-only [s].
POLL_INTERVAL_S = 50e-6

_fence_lock = threading.Lock()


def full_fence() -> None:
    """A full memory barrier on x86-64 (see the module docstring for why and where it holds)."""
    _fence_lock.acquire(False)
    _fence_lock.release()


def wait_until(addr: int, expected: int, deadline_ns: int, ts: Timespec) -> int:
    """Block while the 32-bit word at ``addr`` equals ``expected``, until ``deadline_ns`` (monotonic).

    Returns 0 when woken or when the word already differed, ``errno.ETIMEDOUT`` at the deadline,
    ``errno.EINTR`` when a signal interrupted the wait. Spurious returns are possible: callers
    re-check their condition in a loop. Without futex support it sleeps one poll interval.
    """
    if not FUTEX_AVAILABLE:
        remaining = deadline_ns - time.monotonic_ns()
        if remaining <= 0:
            return errno.ETIMEDOUT
        time.sleep(min(POLL_INTERVAL_S, remaining * 1e-9))
        return 0
    if deadline_ns < 0:
        deadline_ns = 0
    ts.tv_sec = deadline_ns // 1_000_000_000
    ts.tv_nsec = deadline_ns % 1_000_000_000
    r = _syscall(
        _SYS_FUTEX, addr, FUTEX_WAIT_BITSET, expected & LOW32, ctypes.addressof(ts), None, FUTEX_BITSET_MATCH_ANY
    )
    if r == 0:
        return 0
    e = ctypes.get_errno()
    return 0 if e == errno.EAGAIN else e


def wake_all(addr: int) -> None:
    """Wake every process blocked on the futex word at ``addr``."""
    if FUTEX_AVAILABLE:
        _syscall(_SYS_FUTEX, addr, FUTEX_WAKE, _INT_MAX, None, None, 0)


def atomic_add(scratch_addr: int, addr: int, delta: int) -> bool:
    """Atomically add ``delta`` (-2048..2047) to the 32-bit word at ``addr``; False if unsupported.

    Done by the kernel with ``FUTEX_WAKE_OP`` (which wakes nobody: zero waiters on ``scratch_addr``),
    because Python has no atomic read-modify-write on shared memory. Both addresses must be in a
    writable shared mapping.
    """
    if not FUTEX_AVAILABLE:
        return False
    op = (_FUTEX_OP_ADD << 28) | ((delta & 0xFFF) << 12)
    r = _syscall(_SYS_FUTEX, scratch_addr, FUTEX_WAKE_OP, 0, None, addr, op)
    return r >= 0
