"""The cyclic runtime: nodes, schedules, the two clocks, per-process set-up, stats, the supervisor.

It knows schedules, not math: a node (:class:`Node`) is configured once and then ``cycle()``d by a
clock (:mod:`nasrem.runtime.clock`) at the times its :class:`Schedule` says, in its own OS process
started and watched by the :class:`Supervisor`.
"""

from __future__ import annotations

from nasrem.runtime.clock import LockstepClock, RealTimeClock
from nasrem.runtime.lockstep import LockstepPlan
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.rt import RtOptions, RtReport
from nasrem.runtime.schedule import Input, Schedule
from nasrem.runtime.spec import NodeSpec, RestartPolicy
from nasrem.runtime.stats import NodeState, percentiles_from_histogram, stats_record_spec
from nasrem.runtime.supervisor import Health, NodeHealth, Supervisor

__all__ = [
    "Health",
    "Input",
    "LockstepClock",
    "LockstepPlan",
    "Node",
    "NodeContext",
    "NodeHealth",
    "NodeSpec",
    "NodeState",
    "RealTimeClock",
    "RestartPolicy",
    "RtOptions",
    "RtReport",
    "Schedule",
    "Supervisor",
    "percentiles_from_histogram",
    "stats_record_spec",
]
