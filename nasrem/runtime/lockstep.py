"""The lockstep plan: which node waits for which, at every base tick, as plain data.

In lockstep the simulated arm's tick k (the base tick) drives every node. A node with period P and
phase φ (in base ticks) runs at ticks k ≡ φ (mod P). Before running tick k it waits until, for each
dependency (M, offset), node M has *completed* its last due tick at or before ``k - offset``
(``stats.M`` carries M's last completed tick; M publishes it after all its outputs of that tick).
Two kinds of dependency make the run deterministic:

* **inputs**: the node reads record R (writer M) with lag L: offset = L. ``hw`` computing tick k
  from the executor's command of tick k-1 is ``Input("td.command", 1)``; SP reading the arm's
  sample of tick k is ``Input("hw.sample", 0)``.
* **back-pressure**: M must not overwrite R before every reader has read the version it needs. A
  reader C of R with lag L needs M's value of tick t for its ticks up to ``k - 1 + L`` when M is about
  to run tick k, so M waits for C with offset ``1 - L``.

With both, every read returns exactly the value of the producer's tick the reader asked for, whatever
the scheduling, so two runs of the same configuration are bit-identical.

An input record its producer *releases on publish* (:attr:`~nasrem.runtime.ports.Ports.release_on_publish`:
published at most once per cycle, stamped with the cycle's tick) gives a dependency of its own, met
as soon as the record carries the tick needed, or else when the producer completes it (a cycle that
publishes nothing, such as SP without a new sample): the reader starts while the producer finishes
the rest of its cycle (its history rings, its statistics), which on the servo chain is where a
quarter of a tick went. The read is still of exactly the tick asked for: the producer publishes the
record once in that cycle and back-pressure holds its next one. :meth:`LockstepPlan.check`
simulates the plan over a few hyper-periods and raises :class:`ConfigError` naming the nodes of a
dependency cycle (a deadlock) before any process starts.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass

from nasrem.errors import ConfigError
from nasrem.gds.layout import Layout
from nasrem.runtime.schedule import Schedule


def last_due(period: int, phase: int, x: int) -> int:
    """The last tick ``t <= x`` with ``t ≡ phase (mod period)`` and ``t >= 0``; -1 if there is none."""
    if x < phase:
        return -1
    return phase + ((x - phase) // period) * period


@dataclass(frozen=True)
class Dependency:
    """Wait, before tick k, until node ``node`` has completed ``last_due(period, phase, k - offset)``."""

    node: str
    period: int
    phase: int
    offset: int
    why: str
    #: A record the producer releases on publish: the dependency is also met once that record
    #: carries the tick required ("" = only the producer's completion meets it).
    via: str = ""

    def required(self, k: int) -> int:
        """The tick of ``node`` that must be complete before tick ``k`` runs (-1: none)."""
        return last_due(self.period, self.phase, k - self.offset)


@dataclass(frozen=True)
class NodePlan:
    """One node's grid (in base ticks) and its dependencies."""

    name: str
    period: int
    phase: int
    deps: tuple[Dependency, ...]

    def due(self, k: int) -> bool:
        """Whether the node runs at tick ``k``."""
        return k >= self.phase and (k - self.phase) % self.period == 0

    def next_due(self, k: int) -> int:
        """The first tick ``>= k`` at which the node runs."""
        if k <= self.phase:
            return self.phase
        return self.phase + -(-(k - self.phase) // self.period) * self.period


@dataclass(frozen=True)
class LockstepPlan:
    """The plans of all nodes of a run; picklable, built once by the supervisor."""

    base_period_ns: int
    nodes: Mapping[str, NodePlan]

    @classmethod
    def build(
        cls,
        layout: Layout,
        schedules: Mapping[str, Schedule],
        base_period_ns: int,
        release_on_publish: Mapping[str, Collection[str]] | None = None,
    ) -> LockstepPlan:
        """Derive input and back-pressure dependencies from schedules and the layout's writers
        (``release_on_publish``: per node, the outputs its readers may start on, see the module
        docstring)."""
        released = release_on_publish or {}
        grids: dict[str, tuple[int, int]] = {}
        for name, s in schedules.items():
            if s.period_ns % base_period_ns:
                raise ConfigError(
                    f"nodes.{name}.period_ns",
                    f"period {s.period_ns} ns is not a multiple of the base period {base_period_ns} ns",
                )
            grids[name] = (s.period_ns // base_period_ns, s.phase_ns // base_period_ns)
        deps: dict[str, dict[str, Dependency]] = {n: {} for n in schedules}  # on completion, per producer
        early: dict[str, list[Dependency]] = {n: [] for n in schedules}  # on a record's publication

        def add(node: str, dep: Dependency) -> None:
            old = deps[node].get(dep.node)
            if old is None or dep.offset < old.offset:  # smaller offset = stronger requirement
                deps[node][dep.node] = dep

        for name, s in schedules.items():
            for inp in s.inputs:
                if not layout.has(inp.record):
                    raise ConfigError(
                        f"nodes.{name}.schedule.inputs", f"input {inp.record!r} is not a record of the layout"
                    )
                producer = layout.area(inp.record).spec.writer
                if producer == name or producer not in schedules:
                    continue  # own record, or written outside the node set (constant during the run)
                pp, pf = grids[producer]
                why = f"input {inp.record} lag {inp.lag_ticks}"
                if inp.record in released.get(producer, ()) and layout.area(inp.record).kind == "record":
                    early[name].append(Dependency(producer, pp, pf, inp.lag_ticks, why, via=inp.record))
                else:
                    add(name, Dependency(producer, pp, pf, inp.lag_ticks, why))
                if not inp.holds_back:
                    continue
                cp, cf = grids[name]
                add(
                    producer,
                    Dependency(name, cp, cf, 1 - inp.lag_ticks, f"back-pressure: {name} reads {inp.record}"),
                )
        for n in schedules:  # a record's dependency met anyway by a completion required at the same tick
            for d in early[n]:
                done = deps[n].get(d.node)
                if done is None or done.offset > d.offset:
                    deps[n][f"{d.node} {d.via}"] = d
        nodes = {
            n: NodePlan(n, grids[n][0], grids[n][1], tuple(sorted(deps[n].values(), key=lambda d: (d.node, d.via))))
            for n in schedules
        }
        return cls(base_period_ns, nodes)

    def check(self, horizon: int | None = None) -> None:
        """Simulate the plan for ``horizon`` ticks (default: 3 hyper-periods); raise on a deadlock."""
        if not self.nodes:
            return
        if horizon is None:
            hyper = math.lcm(*(p.period for p in self.nodes.values()))
            horizon = 3 * hyper + max(p.phase for p in self.nodes.values()) + 4
            horizon = min(horizon, 100_000)
        done = {n: -1 for n in self.nodes}
        nxt = {n: p.next_due(0) for n, p in self.nodes.items()}
        while True:
            progressed = False
            for n, p in self.nodes.items():
                while nxt[n] < horizon and all(done[d.node] >= d.required(nxt[n]) for d in p.deps):
                    done[n] = nxt[n]
                    nxt[n] += p.period
                    progressed = True
            if all(nxt[n] >= horizon for n in self.nodes):
                return
            if not progressed:
                stuck = [
                    f"{n} at tick {nxt[n]} waits for "
                    + ", ".join(
                        f"{d.node} tick {d.required(nxt[n])} ({d.why})"
                        for d in p.deps
                        if done[d.node] < d.required(nxt[n])
                    )
                    for n, p in self.nodes.items()
                    if nxt[n] < horizon
                ]
                raise ConfigError("nodes", "lockstep schedule deadlocks: " + "; ".join(stuck))
