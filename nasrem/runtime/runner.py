"""The body of every node process: set up, attach, configure, wait for the start, cycle, shut down.

:func:`run_node` is the target the supervisor starts from its fork server (``multiprocessing``
``forkserver``, :mod:`nasrem.runtime.fork_server`: a fresh interpreter with the node modules
imported, which dies with the supervisor). The process dies with its parent, the fork server:
``PR_SET_PDEATHSIG`` delivers SIGTERM when it dies (the supervisor's death, even by ``kill -9``, kills
it), and, as a second line, the loop compares ``os.getppid()`` with the fork server's pid every
:data:`PPID_CHECK_NS` and while waiting. SIGTERM sets a stop flag; every
wait in the clocks returns on it within one period or one heartbeat interval. SIGINT is ignored:
Ctrl-C in a terminal reaches the whole process group, and the supervisor stops the nodes in order.

Exit codes: 0 stopped or finished, 1 exception in ``cycle``, 3 exception before the loop
(attach, factory, ``configure``).
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import FrameType

from nasrem.errors import NasremError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.layout import Layout
from nasrem.gds.record import RecordReader
from nasrem.runtime import consumption, rt
from nasrem.runtime.clock import LockstepClock, RealTimeClock
from nasrem.runtime.control import SUPERVISOR_RECORD, RunState
from nasrem.runtime.lockstep import NodePlan
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.spec import NodeSpec
from nasrem.runtime.stats import CycleStats, NodeState, stats_record_name

#: How often the loop checks that the supervisor is still its parent [ns].
PPID_CHECK_NS = 50_000_000

EXIT_OK = 0
EXIT_CYCLE_ERROR = 1
EXIT_SETUP_ERROR = 3

_stop = False


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    global _stop
    _stop = True


def stop_requested() -> bool:
    """Whether this process was asked to stop (SIGTERM)."""
    return _stop


@dataclass(frozen=True)
class ChildParams:
    """What a node process needs besides its :class:`NodeSpec` (built by the supervisor).

    Attributes:
        gds_name: segment name.
        layout: the full layout (with stats and supervisor records).
        clock: ``"realtime"`` or ``"lockstep"``.
        base_period_ns: the run's base tick [ns].
        parent_pid: pid of the parent, the fork server (:mod:`nasrem.runtime.fork_server`), which dies
            with the supervisor; a different parent means the supervisor died.
        cwd, sys_path, env: the supervisor's working directory, ``sys.path`` and environment when it
            started the node (a fork server's children inherit its own, from when it started).
        restarts: times this node was restarted before.
        plan: the node's lockstep plan (lockstep only).
        heartbeat_interval_s: heartbeat while blocked (lockstep, start) [s].
    """

    gds_name: str
    layout: Layout
    clock: str
    base_period_ns: int
    parent_pid: int
    cwd: str
    sys_path: tuple[str, ...]
    env: tuple[tuple[str, str], ...]
    restarts: int = 0
    plan: NodePlan | None = None
    heartbeat_interval_s: float = 0.1


def _say(name: str, message: str) -> None:
    print(f"nasrem node {name}: {message}", file=sys.stderr, flush=True)


def run_node(spec: NodeSpec, params: ChildParams) -> None:
    """Process entry point: runs the node and exits with its exit code."""
    code = _run(spec, params)
    sys.stdout.flush()
    sys.stderr.flush()
    # Skip interpreter finalisation: the segment is closed and nothing else needs flushing, and
    # tearing down Pinocchio/MuJoCo/numpy takes seconds on a loaded machine, which would keep a
    # node alive long after its supervisor died.
    os._exit(code)


def _run(spec: NodeSpec, params: ChildParams) -> int:
    global _stop
    _stop = False
    signal.signal(signal.SIGTERM, _on_sigterm)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    rt.set_process_name(spec.name)
    report = rt.setup_process(spec.rt)  # (arms the parent-death signal)
    if report.problems and (spec.rt.priority is not None or spec.rt.cpus is not None):
        _say(spec.name, "real-time set-up: " + report.summary())
    if os.getppid() != params.parent_pid:
        return EXIT_OK  # the supervisor (and with it the fork server) died before the signal was armed
    os.chdir(params.cwd)
    sys.path[:] = params.sys_path
    os.environ.clear()
    os.environ.update(params.env)
    try:
        gds = GlobalDataSystem.attach(params.gds_name, params.layout, spec.name)
    except NasremError as exc:
        _say(spec.name, f"cannot attach: {exc}")
        return EXIT_SETUP_ERROR
    try:
        return _run_attached(spec, params, gds, report)
    finally:
        gds.close()


def _run_attached(spec: NodeSpec, params: ChildParams, gds: GlobalDataSystem, report: rt.RtReport) -> int:
    lockstep = params.clock == "lockstep"
    sup_pid = params.parent_pid
    stats_name = stats_record_name(spec.name)
    prev_reader = gds.reader(stats_name)
    prev = prev_reader.new_value()
    prev_meta = prev_reader.read(prev)
    stats = CycleStats(gds.writer(stats_name))
    last_tick = -1
    if prev_meta.seq:
        stats.load(prev)  # restarted: counters and the last completed tick continue
        last_tick = int(prev["last_tick"])
    stats.set("pid", os.getpid())
    stats.set("restarts", params.restarts)
    stats.set("period_ns", spec.schedule.period_ns)
    stats.set("lockstep", int(lockstep))
    stats.set_error("")
    stats.set_state(NodeState.CONFIGURING)
    stats.publish(last_tick)

    def heartbeat() -> None:
        stats.publish(last_tick)

    def should_stop() -> bool:
        return _stop or os.getppid() != sup_pid

    clock: RealTimeClock | LockstepClock
    node: Node | None = None
    consumed: consumption.ConsumptionLog | None = None
    try:
        if lockstep:
            if params.plan is None:
                raise NasremError(f"node {spec.name!r}: lockstep run without a plan")
            deps = [
                (d, gds.reader(stats_record_name(d.node)), gds.reader(d.via) if d.via else None)
                for d in params.plan.deps
            ]
            clock = LockstepClock(
                params.plan,
                deps,
                params.base_period_ns,
                start_tick=last_tick + 1,
                end_tick=None,
                stop=should_stop,
                heartbeat=heartbeat,
                heartbeat_interval_ns=int(params.heartbeat_interval_s * 1e9),
            )
        else:
            wake = [gds.reader(name) for name in spec.schedule.wake_on]
            wake_any = [gds.reader(name) for name in spec.schedule.wake_on_any]
            clock = RealTimeClock(
                spec.schedule, params.base_period_ns, 0, wake, spec.rt.spin_ns, should_stop, wake_on_any=wake_any
            )
        ctx = NodeContext(
            spec.name, gds, spec.config, spec.schedule, clock, params.restarts, report, spec.ports, heartbeat
        )
        factory = spec.resolve_factory()
        made = factory()
        if not isinstance(made, Node):
            raise NasremError(f"factory {spec.factory!r} returned {type(made).__name__}, not a Node")
        node = made
        node.name = spec.name
        node.configure(ctx)
        if spec.ports is not None and gds.layout.has(consumption.ring_name(spec.name)):  # recording
            consumed = consumption.ConsumptionLog(
                spec.ports, ctx.opened, gds.ring_writer(consumption.ring_name(spec.name))
            )
    except Exception as exc:
        line = f"{type(exc).__name__}: {exc}" if not isinstance(exc, NasremError) else str(exc)
        _say(spec.name, f"setup failed: {line}")
        if not isinstance(exc, NasremError):
            traceback.print_exc()
        stats.set_error(line)
        stats.set_state(NodeState.FAILED)
        stats.publish(last_tick)
        return EXIT_SETUP_ERROR

    # The GC policy before READY, not after the start: a full collection takes tens of ms per process
    # (~27 ms for the executor's heap), and nine processes doing it at the start on 2 cores delayed the
    # first commands by ~80 ms while the arm stood with its drives off.
    rt.freeze_gc(spec.rt, report)
    stats.set_state(NodeState.READY)
    stats.publish(last_tick)
    code = EXIT_OK
    try:
        if not _wait_for_start(gds.reader(SUPERVISOR_RECORD), clock, should_stop, heartbeat, params):
            return EXIT_OK
        gc_every_ns = None if spec.rt.gc_collect_every_s is None else int(spec.rt.gc_collect_every_s * 1e9)
        gc_slack_ns = spec.rt.gc_min_slack_ns
        last_gc = time.monotonic_ns()
        stats.set_state(NodeState.RUNNING)
        stats.publish(last_tick)
        clock.start()
        last_ppid_check = time.monotonic_ns()
        released = _ReleasedOutputs(gds, spec.ports.release_on_publish if lockstep and spec.ports else ())
        while clock.wait():
            released.before()
            t0 = time.monotonic_ns()
            node.cycle(clock.tick, clock.t_ns)
            if consumed is not None:
                consumed.after_cycle(clock.tick)
            t1 = time.monotonic_ns()
            released.check(clock.tick)
            misses = clock.finish(t1)
            stats.record_cycle(clock.lateness_ns, t1 - t0, misses, clock.early)
            last_tick = clock.tick
            stats.publish(last_tick, t1)
            if t1 - last_ppid_check > PPID_CHECK_NS:
                last_ppid_check = t1
                if os.getppid() != sup_pid:
                    _say(spec.name, "supervisor gone, exiting")
                    break
            if gc_every_ns is not None and t1 - last_gc >= gc_every_ns and clock.slack_ns(t1) >= gc_slack_ns:
                gc.collect(0)
                last_gc = time.monotonic_ns()
                stats.set("gc_collections", stats.get("gc_collections") + 1)
    except Exception as exc:
        line = f"{type(exc).__name__} in cycle at tick {clock.tick}: {exc}"
        _say(spec.name, line)
        traceback.print_exc()
        stats.set_error(line)
        stats.set_state(NodeState.FAILED)
        stats.publish(last_tick)
        code = EXIT_CYCLE_ERROR
    finally:
        gc.enable()
        try:
            node.shutdown()
        except Exception as exc:
            _say(spec.name, f"shutdown failed: {type(exc).__name__}: {exc}")
    if code == EXIT_OK:
        stats.set_state(NodeState.DONE)
        stats.publish(last_tick)
    return code


class _ReleasedOutputs:
    """Holds a node to its :attr:`~nasrem.runtime.ports.Ports.release_on_publish` promise in lockstep:
    each such record published at most once per cycle and stamped with no later tick than the
    cycle's, since its readers start on that publication (a second one would race with them)."""

    def __init__(self, gds: GlobalDataSystem, names: Sequence[str]) -> None:
        self._readers = [gds.reader(n) for n in names]
        self._seqs = [0] * len(self._readers)

    def before(self) -> None:
        for i, r in enumerate(self._readers):
            self._seqs[i] = r.seq()

    def check(self, tick: int) -> None:
        for i, r in enumerate(self._readers):
            published = (r.seq() - self._seqs[i]) // 2
            if published > 1:
                raise NasremError(
                    f"{r.name} published {published} times in the cycle of tick {tick}; it is released on publish"
                )
            if published and r.cycle() > tick:
                raise NasremError(
                    f"{r.name} stamped with tick {r.cycle()} in the cycle of tick {tick}; it is released on publish"
                )


def _wait_for_start(
    sup: RecordReader,
    clock: RealTimeClock | LockstepClock,
    should_stop: Callable[[], bool],
    heartbeat: Callable[[], None],
    params: ChildParams,
) -> bool:
    """Block until the supervisor says RUNNING (then take its epoch and end tick); False = stop."""
    value = sup.new_value()
    interval_ns = int(params.heartbeat_interval_s * 1e9)
    while True:
        meta = sup.read(value)
        if meta.seq and meta.consistent:
            state = int(value["state"])
            if state == RunState.RUNNING:
                if isinstance(clock, RealTimeClock):
                    clock.epoch_ns = int(value["epoch_ns"])
                else:
                    end = int(value["end_tick"])
                    clock.end_tick = None if end < 0 else end
                return True
            if state >= RunState.STOPPING:
                return False
        if should_stop():
            return False
        sup.wait_newer_until(meta.seq, time.monotonic_ns() + interval_ns)
        heartbeat()
