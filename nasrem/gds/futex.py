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

Once a writer has seen a waiter, it wakes at every publish and no longer fences or looks at the count
(:meth:`~nasrem.gds.record.RecordWriter.publish`). That is safe without the fence: the kernel orders
``FUTEX_WAKE`` against a concurrent ``FUTEX_WAIT`` itself (the waker's full barrier before it looks
for waiters pairs with the waiter's after it queues itself and before it reads the word), so a waiter
that read the old ``seq`` is found and woken. It takes the fence and a load of a cache line another
CPU last wrote off the hand-off: 0.10-0.13 of the bare Python futex hand-off in the paired bench
(``nasrem.gds.bench.bench_paired_handoffs``). Its cost is the same as a dead reader's: a writer whose
blocking readers have all closed keeps making the wake call.

Waiting for *any* of several words (:class:`AnyOf`) is one ``futex_waitv`` system call (Linux 5.16 and
later): the waiter blocks on every word at once and returns when one of them changes, so a wait for
"this record, or else its producer's end of cycle" needs no polling. Where the call is missing
(:data:`FUTEX_WAITV_AVAILABLE` False) callers keep to single-word waits.
"""

from __future__ import annotations

import ctypes
import errno
import platform
import threading
import time
from collections.abc import Callable

_SYS_FUTEX = {"x86_64": 202, "amd64": 202, "aarch64": 98, "arm64": 98}.get(platform.machine().lower())

FUTEX_WAIT_BITSET = 9
FUTEX_WAKE_BITSET = 10
FUTEX_WAKE = 1
FUTEX_WAKE_OP = 5
FUTEX_BITSET_MATCH_ANY = 0xFFFFFFFF
_FUTEX_OP_ADD = 1
_INT_MAX = 0x7FFFFFFF
#: The count of a wake of every waiter.
WAKE_ALL = _INT_MAX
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

_SYS_FUTEX_WAITV = {"x86_64": 449, "amd64": 449, "aarch64": 449, "arm64": 449}.get(platform.machine().lower())
_FUTEX2_SIZE_U32 = 0x02  # (no FUTEX2_PRIVATE: the words are in shared memory, keyed by their page)
_CLOCK_MONOTONIC = 1


class _WaitV(ctypes.Structure):
    """``struct futex_waitv``: the expected value, the word's address, its size flags."""

    _fields_ = [
        ("val", ctypes.c_uint64),
        ("uaddr", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("rsv", ctypes.c_uint32),
    ]


# A function object of its own (``[]`` does not share the cached ``_libc.syscall``, whose argument
# types are the futex call's).
_syscall_waitv = _libc["syscall"]
_syscall_waitv.restype = ctypes.c_long
_syscall_waitv.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_uint, ctypes.c_uint, ctypes.c_void_p, ctypes.c_int]


def _waitv(waiters: ctypes.Array[_WaitV], n: int, ts: Timespec) -> int:
    """One ``futex_waitv`` with an absolute CLOCK_MONOTONIC deadline: the index of the word that
    woke us, or ``-errno``."""
    r = _syscall_waitv(_SYS_FUTEX_WAITV, ctypes.addressof(waiters), n, 0, ctypes.addressof(ts), _CLOCK_MONOTONIC)
    return r if r >= 0 else -ctypes.get_errno()


def _probe_waitv() -> bool:
    if not FUTEX_AVAILABLE or _SYS_FUTEX_WAITV is None:
        return False
    word = ctypes.c_uint32(0)
    arr = (_WaitV * 1)()
    arr[0].val, arr[0].uaddr, arr[0].flags = 1, ctypes.addressof(word), _FUTEX2_SIZE_U32
    try:
        r = _waitv(arr, 1, Timespec(0, 0))  # the word is 0, not 1: returns at once with EAGAIN
    except (OSError, AttributeError):
        return False
    return r == -errno.EAGAIN


#: Whether ``futex_waitv`` works here (Linux >= 5.16): :class:`AnyOf` needs it.
FUTEX_WAITV_AVAILABLE = _probe_waitv()
#: Poll interval used when futexes are unavailable or the mapping is read-only [s].
POLL_INTERVAL_S = 50e-6

_fence_lock = threading.Lock()


def full_fence() -> None:
    """A full memory barrier on x86-64 (see the module docstring for why and where it holds)."""
    _fence_lock.acquire(False)
    _fence_lock.release()


def set_deadline(ts: Timespec, deadline_ns: int) -> None:
    """``ts`` = the absolute CLOCK_MONOTONIC deadline [ns] (a past one as 0: return at once)."""
    deadline_ns = max(0, deadline_ns)
    ts.tv_sec = deadline_ns // 1_000_000_000
    ts.tv_nsec = deadline_ns % 1_000_000_000


def cycle_bits(cycle: int) -> int:
    """The wake bitset of a publish stamped ``cycle``: one of 31 bits by the cycle (every bit for a
    negative cycle). A waiter for exactly that cycle waits on that bit alone (:func:`wait_until`'s
    ``bits``), so a producer's publishes of other cycles do not wake it; a waiter for any publish
    waits on every bit (``FUTEX_BITSET_MATCH_ANY``) and is woken by all."""
    return FUTEX_BITSET_MATCH_ANY if cycle < 0 else 1 << (cycle % 31)


def wait_until(addr: int, expected: int, deadline_ns: int, ts: Timespec, bits: int = FUTEX_BITSET_MATCH_ANY) -> int:
    """Block while the 32-bit word at ``addr`` equals ``expected``, until ``deadline_ns`` (monotonic);
    ``bits``: the wakes to answer (:func:`cycle_bits`; default: every one).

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
    set_deadline(ts, deadline_ns)
    r = _syscall(_SYS_FUTEX, addr, FUTEX_WAIT_BITSET, expected & LOW32, ctypes.addressof(ts), None, bits)
    if r == 0:
        return 0
    e = ctypes.get_errno()
    return 0 if e == errno.EAGAIN else e


def wake_all(addr: int, bits: int = FUTEX_BITSET_MATCH_ANY) -> int:
    """Wake every process blocked on the futex word at ``addr`` whose wait answers ``bits``
    (default: all of them); returns how many were woken (0 without futex support)."""
    if not FUTEX_AVAILABLE:
        return 0
    return max(0, int(_syscall(_SYS_FUTEX, addr, FUTEX_WAKE_BITSET, _INT_MAX, None, None, bits)))


def raw_futex_call() -> tuple[Callable[..., int], int | None]:
    """The ``syscall`` function the calls here make and ``SYS_futex``, for a caller on the hand-off's
    path that makes the call itself, a Python frame less (:meth:`~nasrem.gds.record.RecordWriter.publish`
    after a waiter has been seen, :func:`~nasrem.gds.record.wait_word`): ``fn(nr, addr, op, val,
    timeout_addr, None, bits)``, ``-1`` with ``ctypes.get_errno()`` set on failure."""
    return _syscall, _SYS_FUTEX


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


class AnyOf:
    """A wait on several 32-bit futex words at once (``futex_waitv``); built once, reused per wait.

    Args:
        addrs: the words' addresses (in writable shared mappings, as for :func:`wait_until`).
    """

    def __init__(self, addrs: list[int]) -> None:
        if not FUTEX_WAITV_AVAILABLE:
            raise OSError(errno.ENOSYS, "futex_waitv is not available on this kernel")
        if not 1 <= len(addrs) <= 128:
            raise ValueError(f"futex_waitv takes 1 to 128 words, got {len(addrs)}")
        self._n = len(addrs)
        self._w = (_WaitV * self._n)()
        for i, a in enumerate(addrs):
            self._w[i].uaddr = a
            self._w[i].flags = _FUTEX2_SIZE_U32
        self._ts = Timespec()

    def wait_until(self, expected: list[int], deadline_ns: int) -> int:
        """Block while every word ``i`` equals ``expected[i]`` (low 32 bits), until ``deadline_ns``.

        Returns 0 when woken or when a word already differed, ``errno.ETIMEDOUT`` at the deadline,
        ``errno.EINTR`` on a signal. Callers re-check their condition (spurious returns are possible).
        """
        w = self._w
        for i in range(self._n):
            w[i].val = expected[i] & LOW32
        set_deadline(self._ts, deadline_ns)
        r = _waitv(w, self._n, self._ts)
        if r >= 0 or r == -errno.EAGAIN:
            return 0
        return -r
