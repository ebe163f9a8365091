"""Per-process real-time set-up: timer slack, priority, affinity, garbage collector, parent death.

:func:`setup_process` applies an :class:`RtOptions` and returns an :class:`RtReport` saying what took
effect: a request that the machine refuses (no ``CAP_SYS_NICE`` for ``SCHED_FIFO``, a CPU outside the
allowed set) is reported, never fatal.

Garbage collector policy (``gc="freeze"``, the default): after ``configure()`` the node calls
``gc.collect(); gc.freeze(); gc.disable()``. Everything allocated so far moves to a permanent
generation the collector never scans again, and no collection can start inside a cycle. Memory is
still freed by reference counting; only reference *cycles* created in the loop would leak, and the
cycle must not allocate anyway. ``RtOptions.gc_collect_every_s`` optionally runs a young-generation
collection (``gc.collect(0)``) at most that often, right after a cycle that left at least
``gc_min_slack_ns`` before the next deadline: a low-priority moment chosen by the runner. The default
is never. ``gc="default"`` leaves the collector alone (for debugging).
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import signal
import time
from dataclasses import dataclass, field

from nasrem.errors import ConfigError

PR_SET_PDEATHSIG = 1
PR_SET_NAME = 15
PR_SET_TIMERSLACK = 29
CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1

_libc = ctypes.CDLL(None, use_errno=True)
_prctl = _libc.prctl
_prctl.restype = ctypes.c_int
_prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
_clock_nanosleep = _libc.clock_nanosleep
_clock_nanosleep.restype = ctypes.c_int
_clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_sleep_ts = _Timespec()
_sleep_ts_addr = ctypes.addressof(_sleep_ts)


def nanosleep_until(t_ns: int) -> int:
    """``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` until ``t_ns`` [ns]; 0, or EINTR on a signal."""
    if t_ns <= 0:
        return 0
    _sleep_ts.tv_sec = t_ns // 1_000_000_000
    _sleep_ts.tv_nsec = t_ns % 1_000_000_000
    return _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, _sleep_ts_addr, None)


def sleep_until(t_ns: int, spin_ns: int = 0) -> int:
    """Sleep until ``t_ns`` (CLOCK_MONOTONIC) [ns]: an absolute ``clock_nanosleep`` to ``t_ns - spin_ns``,
    then a busy-wait for the rest. Returns 0, or EINTR if a signal cut the sleep short.

    The kernel wakes a sleeper late by its timer slack plus scheduling latency (about 50 µs on the
    project's VMs even with a 1 ns slack; see ``scripts/bench_gds.py``), so a short final spin trades
    a little CPU for punctual wake-ups; ``spin_ns = 0`` never spins.
    """
    target = t_ns - spin_ns
    if time.monotonic_ns() < target:
        r = nanosleep_until(target)
        if r:
            return r
    if spin_ns:
        while time.monotonic_ns() < t_ns:
            pass
    return 0


def set_timer_slack(slack_ns: int = 1) -> bool:
    """``prctl(PR_SET_TIMERSLACK)``: how late the kernel may fire this thread's timers [ns]."""
    return _prctl(PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) == 0


def set_parent_death_signal(sig: int = signal.SIGTERM) -> bool:
    """``prctl(PR_SET_PDEATHSIG)``: the kernel sends ``sig`` to this process when its parent *thread* dies."""
    return _prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0


def set_process_name(name: str) -> bool:
    """``prctl(PR_SET_NAME)``: the name ``ps -o comm``, ``top`` and ``pgrep`` show (at most 15 bytes).

    Every node process is a ``python -c "from multiprocessing.spawn ..."`` otherwise; with its node's
    name (``kinematics``, ``executor``, ...) an operator can tell them apart and ``pgrep -x sp`` works.
    """
    raw = name.encode("utf-8", "replace")[:15]
    return _prctl(PR_SET_NAME, ctypes.cast(ctypes.c_char_p(raw), ctypes.c_void_p).value or 0, 0, 0, 0) == 0


class CpuLatencyRequest:
    """Hold a PM-QoS CPU latency request (``/dev/cpu_dma_latency``) for as long as it is open.

    While any process keeps that file open with a value written to it, the kernel's idle governor
    picks no idle state whose exit latency exceeds the value [µs]; 0 keeps idle CPUs polling instead
    of halting. On a VM that matters more than anywhere: a halted vCPU is woken by the host (a VM
    exit and a host wake-up, tens of µs), and the servo chain wakes a sleeping process at every hop.
    ``cyclictest`` makes the same request by default, so the comparison with it is only fair with
    this held too. Costs power (and host CPU on a VM) while the node set runs.

    Opening needs root (or write access to the device); failures are reported in :attr:`problem`,
    never raised: a run without the request is slower, not wrong.
    """

    PATH = "/dev/cpu_dma_latency"

    def __init__(self, latency_us: int | None) -> None:
        #: The value requested [µs], or None: no request made.
        self.latency_us = latency_us
        self._fd: int | None = None
        #: Why the request could not be made (None: held, or not requested).
        self.problem: str | None = None

    @property
    def held(self) -> bool:
        """Whether the request is in force now."""
        return self._fd is not None

    def __enter__(self) -> CpuLatencyRequest:
        if self.latency_us is None:
            return self
        try:
            fd = os.open(self.PATH, os.O_WRONLY)
        except OSError as exc:
            self.problem = f"{self.PATH}: {exc.strerror or exc}"
            return self
        try:
            os.write(fd, int(self.latency_us).to_bytes(4, "little", signed=True))  # the binary s32 form
        except OSError as exc:
            os.close(fd)
            self.problem = f"{self.PATH}: {exc.strerror or exc}"
            return self
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the file withdraws the request
            self._fd = None


@dataclass(frozen=True)
class RtOptions:
    """Real-time options of one node process.

    Attributes:
        priority: ``SCHED_FIFO`` priority 1..99, or None to stay ``SCHED_OTHER``. Use with care on 2
            cores: a busy FIFO process can starve everything else of a core.
        cpus: CPU numbers to pin the process to, or None.
        timer_slack_ns: timer slack [ns] (Linux default 50 µs).
        spin_ns: final busy-wait before each deadline [ns] (see :func:`sleep_until`).
        gc: ``"freeze"`` (collect, freeze, disable before the loop) or ``"default"``.
        gc_collect_every_s: run ``gc.collect(0)`` at most this often in slack time [s]; None = never.
        gc_min_slack_ns: slack before the next deadline that makes a moment "low priority" [ns].
        pdeathsig: signal the process gets when the supervisor dies.
    """

    priority: int | None = None
    cpus: tuple[int, ...] | None = None
    timer_slack_ns: int = 1
    spin_ns: int = 50_000
    gc: str = "freeze"
    gc_collect_every_s: float | None = None
    gc_min_slack_ns: int = 300_000
    pdeathsig: int = int(signal.SIGTERM)

    def __post_init__(self) -> None:
        if self.priority is not None and not 1 <= self.priority <= 99:
            raise ConfigError("rt.priority", f"SCHED_FIFO priority {self.priority} is outside 1..99")
        if self.gc not in ("freeze", "default"):
            raise ConfigError("rt.gc", f"{self.gc!r} is not one of 'freeze', 'default'")
        if self.spin_ns < 0 or self.timer_slack_ns < 1:
            raise ConfigError("rt.spin_ns", "spin_ns must be >= 0 and timer_slack_ns >= 1")
        if self.cpus is not None:
            object.__setattr__(self, "cpus", tuple(int(c) for c in self.cpus))


@dataclass
class RtReport:
    """What :func:`setup_process` achieved; ``problems`` lists requests that were refused."""

    timer_slack_ns: int | None = None
    pdeathsig: bool = False
    scheduler: str = "SCHED_OTHER"
    cpus: tuple[int, ...] = ()
    gc: str = "default"
    problems: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """One line for logs."""
        text = (
            f"{self.scheduler}, cpus {','.join(map(str, self.cpus)) or '?'}, slack {self.timer_slack_ns} ns, "
            f"gc {self.gc}, pdeathsig {'on' if self.pdeathsig else 'off'}"
        )
        return text + (f" (refused: {'; '.join(self.problems)})" if self.problems else "")


def setup_process(opts: RtOptions, report: RtReport | None = None) -> RtReport:
    """Apply ``opts`` to the calling process except the GC (see :func:`freeze_gc`)."""
    rep = RtReport() if report is None else report
    rep.pdeathsig = set_parent_death_signal(opts.pdeathsig)
    if not rep.pdeathsig:
        rep.problems.append("PR_SET_PDEATHSIG failed")
    if set_timer_slack(opts.timer_slack_ns):
        rep.timer_slack_ns = opts.timer_slack_ns
    else:
        rep.problems.append("PR_SET_TIMERSLACK failed")
    if opts.cpus is not None:
        try:
            os.sched_setaffinity(0, opts.cpus)
        except (OSError, ValueError) as exc:
            rep.problems.append(f"affinity {opts.cpus}: {exc}")
    try:
        rep.cpus = tuple(sorted(os.sched_getaffinity(0)))
    except OSError:
        rep.cpus = ()
    if opts.priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(opts.priority))
            rep.scheduler = f"SCHED_FIFO {opts.priority}"
        except (OSError, PermissionError) as exc:
            rep.problems.append(f"SCHED_FIFO {opts.priority}: {exc.strerror or exc}")
    return rep


def lower_priority(nice: int, idle: bool) -> None:
    """Every thread of this process at nice value ``nice`` and, with ``idle``, under ``SCHED_IDLE``.

    On Linux both are per thread (``setpriority`` and ``sched_setscheduler`` on pid 0 change the
    calling thread only), and a new thread takes its creator's: so every thread there is now (a
    library's pool started before may be there), and the threads they start after. Idempotent: call
    it again after starting a library's threads. Refusals are ignored (an unprivileged user may not
    lower a nice value back; nothing here raises one)."""
    for name in os.listdir("/proc/self/task"):
        tid = int(name)
        with contextlib.suppress(OSError):
            if os.getpriority(os.PRIO_PROCESS, tid) < nice:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
        if idle:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))


def freeze_gc(opts: RtOptions, report: RtReport | None = None) -> None:
    """Apply the GC policy of ``opts`` (call once, after configure and before the run starts)."""
    if opts.gc == "freeze":
        gc.collect()
        gc.freeze()
        gc.disable()
    if report is not None:
        report.gc = opts.gc
