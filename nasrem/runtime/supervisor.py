"""The supervisor: creates the global data system, starts one OS process per node, keeps them alive.

    sup = Supervisor(layout, specs, clock="realtime")
    code = sup.run(duration_s=10.0, on_tick=lambda h: print(h.line()))   # start, watch, stop
    ... read results through sup.gds ...
    sup.close()                                                          # unlinks the segment

Process model: ``multiprocessing`` with the ``forkserver`` start method (:mod:`nasrem.runtime.fork_server`):
one fresh interpreter imports the node modules once and forks each node from itself (no ``fork`` of
a parent that may hold Pinocchio/MuJoCo/Rerun threads or locks; a node starts with its imports done).
The :class:`NodeSpec` travels pickled (the node itself is built in the child from its
``"module:callable"`` factory); ``sys.path``, the working directory and the environment of the moment
travel with it (so tests and scripts can use their own node modules), and each process has a
sentinel the supervisor waits on. Children run with ``OMP/OPENBLAS/MKL_NUM_THREADS=1`` (unless set):
one thread per node process, so signals reach the main thread and the 2 cores are shared only by the
node set; and ``PYTHONHASHSEED=0`` (lockstep runs need it). The processes are daemonic
(``multiprocessing`` terminates them if the supervisor's interpreter exits), so a node cannot itself
start ``multiprocessing`` children.

Watching: every ``poll()`` checks each process (alive? exit code?) and the heartbeat in its stats
record. A dead process, or a RUNNING one whose heartbeat is older than its policy's hang timeout
(also a SIGSTOPped one), is killed if needed and restarted after a back-off, up to the policy's
limit; one more failure is fatal. ``PR_SET_PDEATHSIG`` fires when the parent *thread* exits, so call
``start()``/``poll()``/``run()`` from a long-lived thread (the main thread).

Stopping: on SIGINT/SIGTERM/SIGHUP/SIGUSR1/SIGUSR2 (handlers installed by ``start()`` in the main
thread; with :attr:`Supervisor.controlled_stop` set, once it says the arm is at rest), a fatal
fault, the end of ``duration_s``, or the end of a bounded lockstep run, the nodes are stopped in
reverse start order (SIGTERM, then SIGKILL after ``stop_timeout_s``) and the reason is logged on one
line. The segment is unlinked by ``close()`` (also at interpreter exit, and by the GDS's own atexit
hook); a supervisor killed with ``kill -9`` leaves it to the next start's ``clean_orphans()``.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import FrameType, TracebackType
from typing import Any

import numpy as np

from nasrem.errors import ConfigError, NasremError, RuntimeFault
from nasrem.gds.cleanup import SegmentStatus, clean_orphans
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.layout import Layout
from nasrem.gds.record import RecordReader, RecordWriter
from nasrem.runtime.control import SUPERVISOR_RECORD, RunState, supervisor_record_spec
from nasrem.runtime.fork_server import SERVER_ENV, fork_server_context
from nasrem.runtime.lockstep import LockstepPlan, last_due
from nasrem.runtime.runner import ChildParams, run_node
from nasrem.runtime.spec import NodeSpec
from nasrem.runtime.stats import NodeState, percentiles_from_histogram, stats_record_name, stats_record_spec

#: Lead time between the start signal and the first real-time deadline [ns].
START_LEAD_NS = 20_000_000


@dataclass
class NodeHealth:
    """What the supervisor knows about one node at a ``poll()``."""

    name: str
    pid: int | None
    alive: bool
    state: str
    cycles: int
    misses: int
    max_consecutive_misses: int
    last_tick: int
    heartbeat_age_s: float
    restarts: int
    lateness_p99_us: float
    compute_p99_us: float
    compute_max_us: float
    error: str


@dataclass
class Health:
    """Result of :meth:`Supervisor.poll`: the run and every node."""

    elapsed_s: float
    state: str
    nodes: list[NodeHealth] = field(default_factory=list)
    restarts_total: int = 0
    fault: str | None = None
    stop_requested: str | None = None
    finished: bool = False

    def line(self) -> str:
        """A one-line status (for a terminal status line)."""
        parts = [f"{self.elapsed_s:7.1f}s {self.state}"]
        for n in self.nodes:
            mark = "" if n.alive or n.state == "DONE" else "!"
            parts.append(f"{n.name}{mark}:{n.cycles}c/{n.misses}m/p99 {n.compute_p99_us:.0f}us")
        if self.restarts_total:
            parts.append(f"restarts {self.restarts_total}")
        if self.fault:
            parts.append(f"FAULT {self.fault}")
        return "  ".join(parts)


class _Handle:
    def __init__(self, spec: NodeSpec, index: int) -> None:
        self.spec = spec
        self.index = index
        self.process: Any = None
        self.started_ns = 0
        self.restarts = 0
        self.restart_times_ns: list[int] = []  # when each restart was decided, for the windowed budget
        self.restart_at_ns: int | None = None
        self.finished = False
        self.exitcode: int | None = None
        self.reader: RecordReader | None = None
        self.value: np.ndarray | None = None


def _default_log(message: str) -> None:
    print(f"nasrem supervisor: {message}", file=sys.stderr, flush=True)


class Supervisor:
    """Starts, watches, restarts and stops the node processes of one run.

    Args:
        layout: the run's records and rings; stats records for every node and the supervisor
            record are added (``self.layout`` is the full layout the processes attach with).
        node_specs: the nodes, in start order (stopped in reverse).
        clock: ``"realtime"`` or ``"lockstep"``.
        base_period_ns: the base tick [ns] (default: the gcd of the node periods).
        max_ticks: lockstep only: run base ticks ``0..max_ticks-1`` and finish; None = until stopped.
        run_id: segment run id (default: unique).
        stop_timeout_s: SIGTERM-to-SIGKILL delay per node when stopping [s].
        poll_interval_s: how often :meth:`run` polls [s].
        handle_signals: install SIGINT/SIGTERM/SIGHUP handlers in ``start()`` (main thread only).
        clean_orphans_at_start: remove segments of dead runs before creating ours.
        log: one-line message sink (default: stderr).
        on_created: called with the new global data system before any node starts, to publish the
            records the supervisor writes (e.g. configuration stand-ins) so every node sees them.
    """

    def __init__(
        self,
        layout: Layout,
        node_specs: Sequence[NodeSpec],
        clock: str = "realtime",
        base_period_ns: int | None = None,
        max_ticks: int | None = None,
        run_id: str | None = None,
        stop_timeout_s: float = 2.0,
        poll_interval_s: float = 0.05,
        handle_signals: bool = True,
        clean_orphans_at_start: bool = True,
        log: Callable[[str], None] | None = _default_log,
        on_created: Callable[[GlobalDataSystem], None] | None = None,
    ) -> None:
        if clock not in ("realtime", "lockstep"):
            raise ConfigError("clock", f"{clock!r} is not one of 'realtime', 'lockstep'")
        specs = list(node_specs)
        if not specs:
            raise ConfigError("nodes", "a run needs at least one node")
        names = [s.name for s in specs]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ConfigError("nodes", f"node names must be unique; repeated: {', '.join(sorted(dup))}")
        if base_period_ns is None:
            base_period_ns = math.gcd(*(s.schedule.period_ns for s in specs))
        if base_period_ns <= 0:
            raise ConfigError("base_period_ns", f"{base_period_ns} must be > 0")
        if max_ticks is not None and (clock != "lockstep" or max_ticks <= 0):
            raise ConfigError("max_ticks", "max_ticks is a positive tick count, for lockstep runs only")
        self.layout = layout.with_records([stats_record_spec(n) for n in names] + [supervisor_record_spec(names)])
        for s in specs:
            for key in ("wake_on", "wake_on_any"):
                for rec in getattr(s.schedule, key):
                    if not self.layout.has(rec):
                        raise ConfigError(f"nodes.{s.name}.schedule.{key}", f"{rec!r} is not a record of the layout")
                    if self.layout.area(rec).kind != "record":
                        raise ConfigError(f"nodes.{s.name}.schedule.{key}", f"{rec!r} is a ring, not a record")
        released = {s.name: s.ports.release_on_publish for s in specs if s.ports is not None}
        for name, recs in released.items():
            for rec in recs:
                if self.layout.has(rec) and self.layout.area(rec).kind != "record":
                    raise ConfigError(f"nodes.{name}.ports.release_on_publish", f"{rec!r} is a ring, not a record")
        self.specs = specs
        self.clock = clock
        self.base_period_ns = base_period_ns
        self.max_ticks = max_ticks
        self.plan: LockstepPlan | None = None
        if clock == "lockstep":
            self.plan = LockstepPlan.build(self.layout, {s.name: s.schedule for s in specs}, base_period_ns, released)
            self.plan.check()
        self._run_id = run_id
        self._stop_timeout_s = stop_timeout_s
        self._poll_interval_s = poll_interval_s
        self._handle_signals = handle_signals
        self._clean = clean_orphans_at_start
        self._log = log or (lambda message: None)
        self._on_created = on_created
        self._handles = [_Handle(s, i) for i, s in enumerate(specs)]
        self._by_name = {h.spec.name: h for h in self._handles}
        self._ctx: Any = None  # the fork server's context and pid (at the first start of a node)
        self._parent_pid = 0
        self._gds: GlobalDataSystem | None = None
        self._sup_writer: RecordWriter | None = None
        self._started = False
        self._stopped = False
        self._closed = False
        self._stopping = False
        self._t0_ns = 0
        self._fault: str | None = None
        self._signal_reason: str | None = None
        #: The stop signals received so far, in order (SIGINT, SIGTERM, SIGHUP, SIGUSR1, SIGUSR2).
        self.stop_signals: list[int] = []
        #: Called at every poll once a stop signal arrived, with the signals so far; returns True when
        #: the node set may be stopped (e.g. once the arm is at rest). None: stop at the first signal.
        self.controlled_stop: Callable[[list[int]], bool] | None = None
        self._old_handlers: dict[int, Any] = {}
        self._atexit_registered = False
        #: Segments of dead runs removed by ``start()``.
        self.cleaned: list[SegmentStatus] = []
        #: Why the run stopped (one line), once it has.
        self.reason: str | None = None
        #: 0 after a normal stop, 1 after a fault.
        self.exit_code = 0

    # -- properties --------------------------------------------------------------------------------
    @property
    def gds(self) -> GlobalDataSystem:
        """The run's global data system (readable until :meth:`close`)."""
        if self._gds is None:
            raise RuntimeFault("the supervisor has not been started")
        return self._gds

    @property
    def node_names(self) -> list[str]:
        """Node names in start order."""
        return [h.spec.name for h in self._handles]

    def pid_of(self, name: str) -> int | None:
        """Pid of node ``name``'s current process (None if not running)."""
        h = self._handle(name)
        return None if h.process is None else h.process.pid

    def _handle(self, name: str) -> _Handle:
        try:
            return self._by_name[name]
        except KeyError:
            raise ConfigError("node", f"no node {name!r}; nodes are {', '.join(self._by_name)}") from None

    # -- start -------------------------------------------------------------------------------------
    def start(self) -> None:
        """Create the segment, start every node in order, wait until all are READY, then start them.

        Raises :class:`RuntimeFault` (after stopping everything) if a node fails to come up.
        """
        if self._started:
            raise RuntimeFault("supervisor already started")
        self._started = True
        self._t0_ns = time.monotonic_ns()
        if self._clean:
            self.cleaned = clean_orphans()
            for s in self.cleaned:
                self._log(f"removed orphaned segment {s.name} ({s.reason})")
        self._gds = GlobalDataSystem.create(self.layout, self._run_id, process="supervisor")
        self._install_signal_handlers()
        if not self._atexit_registered:
            atexit.register(self._at_exit)
            self._atexit_registered = True
        w = self._gds.writer(SUPERVISOR_RECORD)
        self._sup_writer = w
        v = w.value
        v["state"] = RunState.STARTING
        v["pid"] = os.getpid()
        v["base_period_ns"] = self.base_period_ns
        v["end_tick"] = -1 if self.max_ticks is None else self.max_ticks
        v["lockstep"] = int(self.clock == "lockstep")
        v["n_nodes"] = len(self._handles)
        v["heartbeat_ns"] = time.monotonic_ns()
        w.publish(0)
        if self._on_created is not None:
            self._on_created(self._gds)
        for h in self._handles:
            h.reader = self._gds.reader(stats_record_name(h.spec.name))
            h.value = h.reader.new_value()
        try:
            for h in self._handles:
                self._spawn(h)
            self._wait_ready()
        except BaseException as exc:
            reason = str(exc) if isinstance(exc, NasremError) else f"start failed: {type(exc).__name__}: {exc}"
            self._fault = reason
            self.stop(reason)
            raise RuntimeFault(reason) from exc
        v["epoch_ns"] = time.monotonic_ns() + START_LEAD_NS
        v["state"] = RunState.RUNNING
        v["heartbeat_ns"] = time.monotonic_ns()
        w.publish(0)
        self._log(
            f"run {self._gds.run_id}: {len(self._handles)} nodes, {self.clock} clock, "
            f"base period {self.base_period_ns / 1e6:g} ms, segment {self._gds.name}"
        )

    def _spawn(self, h: _Handle) -> None:
        # (Started at the first node; started again, with the same set-up, if it has died.)
        self._ctx, self._parent_pid = fork_server_context([spec.factory.partition(":")[0] for spec in self.specs])
        params = ChildParams(
            gds_name=self.gds.name,
            layout=self.layout,
            clock=self.clock,
            base_period_ns=self.base_period_ns,
            parent_pid=self._parent_pid,
            cwd=os.getcwd(),
            sys_path=tuple(sys.path),
            env=tuple({**SERVER_ENV, **os.environ}.items()),
            restarts=h.restarts,
            plan=None if self.plan is None else self.plan.nodes[h.spec.name],
        )
        p = self._ctx.Process(target=run_node, args=(h.spec, params), name=f"nasrem-{h.spec.name}", daemon=True)
        p.start()
        h.process = p
        h.started_ns = time.monotonic_ns()
        h.restart_at_ns = None
        h.exitcode = None
        self._publish_supervisor()

    def _node_state(self, h: _Handle) -> int:
        """The node's state as its *current* process reports it (STARTING until that process has
        published: after a restart the record still holds the previous life's values)."""
        if h.reader is None or h.value is None:
            return NodeState.STARTING
        meta = h.reader.read(h.value)
        if meta.seq == 0:
            return NodeState.STARTING
        if h.process is not None and int(h.value["pid"]) != h.process.pid:
            return NodeState.STARTING
        return int(h.value["state"])

    def _wait_ready(self) -> None:
        while True:
            if self._signal_reason:
                raise RuntimeFault(f"{self._signal_reason} during start-up")
            pending = []
            for h in self._handles:
                state = self._node_state(h)
                if h.process is not None and not h.process.is_alive():
                    raise RuntimeFault(f"node {h.spec.name} {self._exit_text(h)} during start-up")
                if state == NodeState.FAILED:
                    raise RuntimeFault(f"node {h.spec.name} failed during start-up: {self._error_of(h)}")
                if state < NodeState.READY:
                    pending.append(h)
            if not pending:
                return
            for h in pending:
                if time.monotonic_ns() - h.started_ns > h.spec.restart_policy.startup_timeout_s * 1e9:
                    raise RuntimeFault(
                        f"node {h.spec.name} not ready after {h.spec.restart_policy.startup_timeout_s:g} s"
                    )
            multiprocessing.connection.wait([h.process.sentinel for h in pending if h.process], timeout=0.01)

    # -- watch -------------------------------------------------------------------------------------
    def _error_of(self, h: _Handle) -> str:
        if h.value is None:
            return ""
        return bytes(h.value["error"].item()).rstrip(b"\0").decode("utf-8", "replace")

    def _exit_text(self, h: _Handle) -> str:
        p = h.process
        code = None if p is None else p.exitcode
        if code is None:
            return "is running"
        if code < 0:
            try:
                return f"was killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"was killed by signal {-code}"
        err = self._error_of(h)
        return f"exited with code {code}" + (f" ({err})" if err else "")

    def _publish_supervisor(self) -> None:
        w = self._sup_writer
        if w is None:
            return
        v = w.value
        total = 0
        for h in self._handles:
            v["restarts"][h.index] = h.restarts
            v["pids"][h.index] = 0 if h.process is None or h.process.pid is None else h.process.pid
            total += h.restarts
        v["restarts_total"] = total
        v["heartbeat_ns"] = time.monotonic_ns()
        w.publish(0)

    def _kill(self, h: _Handle, sig: int = signal.SIGKILL, timeout_s: float = 1.0) -> None:
        p = h.process
        if p is None:
            return
        if p.is_alive():
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, sig)
                if sig != signal.SIGKILL:
                    os.kill(p.pid, signal.SIGCONT)  # a SIGSTOPped process acts on SIGTERM only once continued
            p.join(timeout_s)
            if p.is_alive():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGKILL)
                p.join(1.0)
        h.exitcode = p.exitcode
        with contextlib.suppress(ValueError):
            p.close()
        h.process = None

    def _failed(self, h: _Handle, reason: str) -> None:
        policy = h.spec.restart_policy
        now = time.monotonic_ns()
        window = policy.restart_window_s
        if window is not None:  # forget restarts older than the window
            h.restart_times_ns = [t for t in h.restart_times_ns if now - t < window * 1e9]
        recent = len(h.restart_times_ns)
        per = "" if window is None else f" in {window:g} s"
        if recent >= policy.max_restarts:
            limit = (
                "no restarts allowed"
                if policy.max_restarts == 0
                else f"restart limit {policy.max_restarts}{per} reached"
            )
            self._fault = f"{reason}; {limit}"
            return
        delay = policy.backoff_for(recent)
        h.restart_at_ns = now + int(delay * 1e9)
        h.restart_times_ns.append(now)
        h.restarts += 1
        self._log(
            f"{reason}; restarting in {delay:.2g} s (restart {recent + 1}/{policy.max_restarts}{per}, "
            f"{h.restarts} in the run)"
        )
        self._publish_supervisor()

    def _finished(self, h: _Handle) -> bool:
        if self.max_ticks is None or h.value is None:
            return False
        if int(h.value["state"]) != NodeState.DONE:
            return False
        plan = h.spec.schedule
        period = plan.period_ns // self.base_period_ns
        phase = plan.phase_ns // self.base_period_ns
        return int(h.value["last_tick"]) >= last_due(period, phase, self.max_ticks - 1)

    def poll(self) -> Health:
        """Check every node once (liveness, heartbeat, restarts due) and return the run's health."""
        if not self._started or self._gds is None:
            raise RuntimeFault("the supervisor has not been started")
        now = time.monotonic_ns()
        lockstep = self.clock == "lockstep"
        nodes: list[NodeHealth] = []
        for h in self._handles:
            state = self._node_state(h)
            if not self._stopping and not h.finished:
                if h.process is None:
                    if h.restart_at_ns is not None and now >= h.restart_at_ns and self._fault is None:
                        self._spawn(h)
                elif not h.process.is_alive():
                    text = self._exit_text(h)
                    h.process.join(0)
                    if h.process.exitcode == 0 and self._finished(h):
                        h.finished = True
                        self._kill(h)
                    else:
                        reason = f"node {h.spec.name} {text}"
                        self._kill(h)
                        self._failed(h, reason)
                elif state == NodeState.RUNNING and h.value is not None:
                    age = now - int(h.value["heartbeat_ns"])
                    limit = h.spec.restart_policy.hang_timeout_ns(h.spec.schedule.period_ns, lockstep)
                    if age > limit:
                        reason = f"node {h.spec.name} hung (no heartbeat for {age / 1e9:.2f} s)"
                        self._kill(h, signal.SIGKILL)
                        self._failed(h, reason)
                elif state < NodeState.READY and now - h.started_ns > h.spec.restart_policy.startup_timeout_s * 1e9:
                    reason = f"node {h.spec.name} not ready after {h.spec.restart_policy.startup_timeout_s:g} s"
                    self._kill(h)
                    self._failed(h, reason)
            nodes.append(self._node_health(h, now))
        if self._sup_writer is not None and not self._stopped:
            self._publish_supervisor()
        return Health(
            elapsed_s=(now - self._t0_ns) / 1e9,
            state="stopped" if self._stopped else ("stopping" if self._stopping else "running"),
            nodes=nodes,
            restarts_total=sum(h.restarts for h in self._handles),
            fault=self._fault,
            stop_requested=self._signal_reason,
            finished=all(h.finished for h in self._handles),
        )

    def _node_health(self, h: _Handle, now: int) -> NodeHealth:
        v = h.value
        alive = h.process is not None and h.process.is_alive()
        pid = None if h.process is None else h.process.pid
        if v is None or h.reader is None or h.reader.seq() == 0:
            return NodeHealth(h.spec.name, pid, alive, "STARTING", 0, 0, 0, -1, math.inf, h.restarts, 0, 0, 0, "")
        lat = percentiles_from_histogram(v["lateness_hist"], (99.0,), float(v["lateness_max_ns"]))
        comp = percentiles_from_histogram(v["compute_hist"], (99.0,), float(v["compute_max_ns"]))
        code = int(v["state"])
        return NodeHealth(
            name=h.spec.name,
            pid=pid,
            alive=alive,
            state=NodeState(code).name if code in NodeState._value2member_map_ else f"?{code}",
            cycles=int(v["cycles"]),
            misses=int(v["misses"]),
            max_consecutive_misses=int(v["max_consecutive_misses"]),
            last_tick=int(v["last_tick"]),
            heartbeat_age_s=(now - int(v["heartbeat_ns"])) / 1e9,
            restarts=h.restarts,
            lateness_p99_us=lat[99.0] / 1e3 if not math.isnan(lat[99.0]) else 0.0,
            compute_p99_us=comp[99.0] / 1e3 if not math.isnan(comp[99.0]) else 0.0,
            compute_max_us=int(v["compute_max_ns"]) / 1e3,
            error=self._error_of(h),
        )

    # -- run / stop --------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None, on_tick: Callable[[Health], Any] | None = None) -> int:
        """Start (if needed), watch until the end, stop; returns the exit code (0 ok, 1 fault).

        The run ends after ``duration_s`` [s], when a bounded lockstep run finishes, on a signal, or
        on a fatal fault. ``on_tick(health)`` is called after every poll. The segment stays readable
        through :attr:`gds` until :meth:`close`.
        """
        if not self._started:
            try:
                self.start()
            except RuntimeFault:
                self.exit_code = 1
                return self.exit_code
        end_ns = None if duration_s is None else time.monotonic_ns() + int(duration_s * 1e9)
        reason = "stopped"
        try:
            while True:
                health = self.poll()
                if on_tick is not None:
                    on_tick(health)
                if self._fault is not None:
                    reason, self.exit_code = self._fault, 1
                    break
                if self._signal_reason is not None and (
                    self.controlled_stop is None or self.controlled_stop(self.stop_signals)
                ):
                    reason = self._signal_reason
                    break
                if health.finished:
                    reason = f"lockstep run finished after {self.max_ticks} ticks"
                    break
                if end_ns is not None and time.monotonic_ns() >= end_ns:
                    reason = f"ran for {duration_s:g} s"
                    break
                sentinels = [h.process.sentinel for h in self._handles if h.process is not None]
                multiprocessing.connection.wait(sentinels, timeout=self._poll_interval_s)
        except BaseException as exc:
            reason, self.exit_code = f"supervisor error: {type(exc).__name__}: {exc}", 1
            self.stop(reason)
            raise
        self.stop(reason)
        return self.exit_code

    def stop(self, reason: str = "stopped") -> None:
        """Stop every node in reverse start order (SIGTERM, then SIGKILL after the timeout). Idempotent."""
        if not self._started or self._stopped:
            return
        self._stopping = True
        w = self._sup_writer
        if w is not None:
            w.value["state"] = RunState.STOPPING
            w.publish(0)
        for h in reversed(self._handles):
            h.restart_at_ns = None
            self._kill(h, signal.SIGTERM, self._stop_timeout_s)
        if w is not None:
            w.value["state"] = RunState.STOPPED
            self._publish_supervisor()
        self._stopped = True
        self.reason = reason
        if self._fault is not None:
            self.exit_code = 1
        self._restore_signal_handlers()
        self._log(f"stopped: {reason}")

    def close(self) -> None:
        """Stop (if needed) and unlink the segment. Idempotent."""
        if self._closed:
            return
        if self._started and not self._stopped:
            self.stop("closed")
        self._closed = True
        if self._gds is not None:
            self._gds.close()
        if self._atexit_registered:
            atexit.unregister(self._at_exit)
            self._atexit_registered = False

    def _at_exit(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    def signal_node(self, name: str, sig: int) -> None:
        """Send ``sig`` to node ``name``'s process (fault injection: SIGKILL, SIGSTOP...)."""
        pid = self.pid_of(name)
        if pid is None:
            raise RuntimeFault(f"node {name} has no running process")
        os.kill(pid, sig)

    # -- signals -----------------------------------------------------------------------------------
    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.stop_signals.append(signum)
        self._signal_reason = f"{signal.Signals(signum).name} received"

    def _install_signal_handlers(self) -> None:
        if not self._handle_signals or threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGUSR1, signal.SIGUSR2):
            self._old_handlers[sig] = signal.signal(sig, self._on_signal)

    def _restore_signal_handlers(self) -> None:
        for sig, old in self._old_handlers.items():
            with contextlib.suppress(ValueError, TypeError):
                signal.signal(sig, old)
        self._old_handlers.clear()

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
