"""The real nodes of a run in one process, stepped in the order of the run's own lockstep plan.

:class:`InProcessNodeSet` configures every node of a configuration (or some of them) on one real
global data system, each under its own process name (so the one-writer checks hold) and with its
declared ports, and steps them tick by tick with no processes and no waiting. The order within a tick
is the lockstep plan's (:class:`~nasrem.runtime.lockstep.LockstepPlan`, built from the same
declarations as a multi-process lockstep run): a node runs once every dependency it has on the other
nodes stepped at that tick is met, so it reads exactly what it would read in the multi-process run.
Reference tests and the bench's per-node figures run the real nodes through it.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

from nasrem.errors import NasremError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.nodeset import build_node_layout, build_node_specs, servo_period_ns
from nasrem.runtime.control import supervisor_record_spec
from nasrem.runtime.lockstep import LockstepPlan
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.spec import NodeSpec
from nasrem.runtime.stats import stats_record_spec


class _InProcessClock:
    """The clock interface a node sees (kind, periods, now): the tick's time in lockstep."""

    def __init__(self, kind: str, period_ns: int, base_period_ns: int) -> None:
        self.kind = kind
        self.period_ns = period_ns
        self.base_period_ns = base_period_ns
        self.t_ns = 0

    def now_ns(self) -> int:
        return time.monotonic_ns() if self.kind == "realtime" else self.t_ns


class InProcessNodeSet:
    """Every node of a configuration configured in this process on one real segment (no processes).

    Args:
        cfg: a validated run configuration.
        clock_kind: what the nodes see: ``lockstep`` (deterministic publish times, the tick's time) or
            ``realtime`` (wall-clock publish times, as in a real-time run).
        names: only these nodes (default: the run's whole node set).
    """

    def __init__(self, cfg: dict[str, Any], clock_kind: str = "lockstep", names: tuple[str, ...] | None = None) -> None:
        all_specs = build_node_specs(cfg)
        specs = [s for s in all_specs if names is None or s.name in names]
        self.base_ns = servo_period_ns(cfg)
        all_names = [s.name for s in all_specs]
        layout = build_node_layout(cfg, [stats_record_spec(n) for n in all_names] + [supervisor_record_spec(all_names)])
        self.layout = layout
        self.plan = LockstepPlan.build(layout, {s.name: s.schedule for s in specs}, self.base_ns)
        self.gds = GlobalDataSystem.create(layout, process="supervisor")
        self.handles: list[GlobalDataSystem] = []
        self.nodes: list[tuple[NodeSpec, Node, _InProcessClock]] = []
        #: Each node's context (its readers: what a replay pins).
        self.contexts: dict[str, NodeContext] = {}
        #: The last tick each node completed (-1: none yet).
        self.done: dict[str, int] = {s.name: -1 for s in specs}
        try:
            for spec in specs:
                g = GlobalDataSystem.attach(self.gds.name, layout, spec.name)
                self.handles.append(g)
                clock = _InProcessClock(clock_kind, spec.schedule.period_ns, self.base_ns)
                ctx = NodeContext(spec.name, g, spec.config, spec.schedule, clock, ports=spec.ports)
                node = spec.resolve_factory()()
                node.name = spec.name
                node.configure(ctx)
                self.nodes.append((spec, node, clock))
                self.contexts[spec.name] = ctx
        except BaseException:
            self.close()
            raise
        #: Per node, the time of each cycle [ns] (filled by :meth:`step` when ``timed``).
        self.times: dict[str, list[int]] = {s.name: [] for s, _, _ in self.nodes}
        #: The nodes the last :meth:`step` ran, in the order it ran them.
        self.last_order: list[str] = []

    def step(self, tick: int, timed: bool = False, only: set[str] | None = None) -> None:
        """Run every node due at ``tick`` once, in the plan's order (``only``: just these nodes, e.g.
        to make one miss its cycle; the order then holds among those stepped).
        Nodes run from the same tick's dependencies on: who writes what another reads at this tick
        first, a reader of the previous tick's value before its writer overwrites it.

        Raises:
            NasremError: the nodes due cannot all run within the tick (a dependency on a later tick of
                another node, which a multi-process run meets by letting that node run ahead).
        """
        t_ns = tick * self.base_ns
        pending = [
            entry
            for entry in self.nodes
            if self.plan.nodes[entry[0].name].due(tick) and (only is None or entry[0].name in only)
        ]
        stepping = {entry[0].name for entry in pending}
        self.last_order = []
        while pending:
            ready = next((e for e in pending if not self._unmet(e[0].name, tick, stepping)), None)
            if ready is None:
                waits = "; ".join(f"{e[0].name} waits for {self._unmet(e[0].name, tick, stepping)}" for e in pending)
                raise NasremError(f"in-process step of tick {tick} cannot order its nodes: {waits}")
            pending.remove(ready)
            spec, node, ck = ready
            ck.t_ns = t_ns
            if timed:
                t0 = time.perf_counter_ns()
                node.cycle(tick, t_ns)
                self.times[spec.name].append(time.perf_counter_ns() - t0)
            else:
                node.cycle(tick, t_ns)
            self.done[spec.name] = tick
            self.last_order.append(spec.name)

    def _unmet(self, name: str, tick: int, stepping: set[str]) -> list[str]:
        """The dependencies on nodes stepped at ``tick`` that order them before ``name`` and are not
        met yet (one on an earlier tick a skipped step left out cannot be met any more: it is not an
        order within this tick)."""
        return [
            f"{d.node} tick {d.required(tick)}"
            for d in self.plan.nodes[name].deps
            if d.node in stepping and d.required(tick) >= tick and self.done[d.node] < d.required(tick)
        ]

    def close(self) -> None:
        """Shut the nodes down and unlink the segment."""
        for _, node, _ in self.nodes:
            with contextlib.suppress(Exception):
                node.shutdown()
        for g in self.handles:
            with contextlib.suppress(Exception):
                g.close()
        self.gds.close()

    def __enter__(self) -> InProcessNodeSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
