"""The cyclic node: configure once, ``cycle()`` at every tick, ``shutdown()`` at the end.

A node is what a process *computes*; when it runs is its :class:`~nasrem.runtime.schedule.Schedule`,
how time passes is the clock (:mod:`nasrem.runtime.clock`), both chosen by the supervisor. So a
node's math can be tested by calling ``configure`` and ``cycle`` directly, without processes.

State machine (published in ``stats.<node>``, :class:`~nasrem.runtime.stats.NodeState`)::

    STARTING -> CONFIGURING -> READY -> RUNNING -> STOPPING -> DONE
                      \\______________________\\___________-> FAILED (exception; exit code 1, or 3 in configure)

Rules for ``cycle``: read inputs into arrays allocated in ``configure``, compute, publish; no
allocation, no reconfiguration, no blocking calls (the clock does the waiting).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.record import RecordReader, RecordWriter
from nasrem.gds.ring import RingReader, RingWriter
from nasrem.runtime.rt import RtReport
from nasrem.runtime.schedule import Schedule


class Clock(Protocol):
    """What a node may ask its clock (see :mod:`nasrem.runtime.clock`)."""

    kind: str
    period_ns: int
    base_period_ns: int

    def now_ns(self) -> int:
        """Current time [ns]: monotonic in real time, the tick's simulated time in lockstep."""
        ...


@dataclass
class NodeContext:
    """Everything ``configure`` gets: the attached global data system, config, schedule and clock.

    Attributes:
        name: the node's name (its writer identity in the layout).
        gds: the global data system, attached as process ``name``.
        config: the node's configuration dictionary (validated by the node in ``configure``).
        schedule: the node's schedule.
        clock: the clock the node runs under (``clock.kind`` is ``"realtime"`` or ``"lockstep"``).
        restarts: how many times the supervisor has restarted this node before.
        rt: what the real-time set-up achieved.
    """

    name: str
    gds: GlobalDataSystem
    config: dict[str, Any]
    schedule: Schedule
    clock: Clock
    restarts: int = 0
    rt: RtReport = field(default_factory=RtReport)

    def reader(self, record: str) -> RecordReader:
        """A reader of ``record``."""
        return self.gds.reader(record)

    def writer(self, record: str) -> RecordWriter:
        """The writer of ``record`` (the layout must declare this node as its writer)."""
        return self.gds.writer(record)

    def ring_reader(self, ring: str, start: str = "now") -> RingReader:
        """A reader of ring ``ring`` with its own cursor."""
        return self.gds.ring_reader(ring, start)

    def ring_writer(self, ring: str) -> RingWriter:
        """The writer of ring ``ring``."""
        return self.gds.ring_writer(ring)


class Node:
    """Base class of every cyclic process. Subclasses override :meth:`configure` and :meth:`cycle`."""

    #: The node's name; set by the runner from its :class:`~nasrem.runtime.spec.NodeSpec`.
    name: str = ""

    def configure(self, ctx: NodeContext) -> None:
        """Allocate everything, validate ``ctx.config``, take readers and writers. Called once."""

    def cycle(self, tick: int, t_ns: int) -> None:
        """Do one cycle's work for base tick ``tick`` scheduled at ``t_ns`` [ns]. Must not allocate."""
        raise NotImplementedError(f"node {self.name!r} does not implement cycle()")

    def shutdown(self) -> None:
        """Release resources at the end (also after an error in ``cycle``)."""
