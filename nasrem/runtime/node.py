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

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

from nasrem.errors import NasremError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.layout import Layout
from nasrem.gds.record import RecordReader, RecordWriter
from nasrem.gds.ring import RingReader, RingWriter
from nasrem.runtime.ports import Ports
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


class UndeclaredRecord(NasremError):
    """A node opened a record it did not declare in its :class:`~nasrem.runtime.ports.Ports`."""


@dataclass
class NodeContext:
    """Everything ``configure`` gets: its readers and writers, config, schedule and clock.

    A node opens the records it declared (:meth:`Node.declare`) through :meth:`reader`,
    :meth:`writer`, :meth:`ring_reader` and :meth:`ring_writer`; anything else raises
    :class:`UndeclaredRecord`, so what it reads is what the lockstep plan was derived from. It gets no
    handle on the global data system itself.

    Attributes:
        name: the node's name (its writer identity in the layout).
        gds: the global data system attached as process ``name`` (the runtime's, not the node's).
        config: the node's configuration: for the node set's nodes their ``Node.Config``, a frozen
            dataclass of the typed sections they compute from (nasrem.config.nodes).
        schedule: the node's schedule.
        clock: the clock the node runs under (``clock.kind`` is ``"realtime"`` or ``"lockstep"``).
        restarts: how many times the supervisor has restarted this node before.
        rt: what the real-time set-up achieved.
        ports: what the node declared; None: undeclared (the runtime's own test nodes), nothing checked.
        heartbeat: beats the node's heartbeat while a cycle waits on purpose.
    """

    name: str
    _gds: GlobalDataSystem
    config: Any
    schedule: Schedule
    clock: Clock
    restarts: int = 0
    rt: RtReport = field(default_factory=RtReport)
    ports: Ports | None = None
    #: Beats the node's heartbeat (for a cycle that waits on purpose, e.g. a replay stepped by a person,
    #: so the supervisor does not take it for hung); None outside a runtime.
    heartbeat: Callable[[], None] | None = None
    #: The readers opened through :meth:`reader`, by record (what the node consumed is read from them).
    opened: dict[str, list[RecordReader]] = field(default_factory=dict)

    @property
    def run_id(self) -> str:
        """The run's id (names its segment and its recordings)."""
        return self._gds.run_id

    @property
    def layout(self) -> Layout:
        """The run's layout: every record and ring, with its type and writer."""
        return self._gds.layout

    @property
    def segment(self) -> str:
        """The run's shared-memory segment (to attach under another process's name: a replay's requests)."""
        return self._gds.name

    @property
    def segment_path(self) -> str:
        """The segment's file, ``/dev/shm/<segment>`` (client slots lock its bytes: nasrem.interfaces.client_slots)."""
        return self._gds.path

    def _allowed(self, record: str, what: str) -> None:
        ports = self.ports
        if ports is None:
            return
        if ports.may_write(record) if what == "write" else ports.may_read(record):
            return
        names = ports.outputs if what == "write" else ports.readable
        kind = "outputs" if what == "write" else "inputs or watches"
        raise UndeclaredRecord(
            f"node {self.name!r} opens {record!r} to {what} without declaring it (its {kind}: "
            f"{', '.join(sorted(names)) or 'none'})"
        )

    def reader(self, record: str) -> RecordReader:
        """A reader of ``record`` (declared as an input, a watch, a wake-up or an output)."""
        self._allowed(record, "read")
        r = self._gds.reader(record)
        self.opened.setdefault(record, []).append(r)
        return r

    def writer(self, record: str) -> RecordWriter:
        """The writer of ``record`` (declared as an output; the layout names this node its writer),
        stamping each publish with the node's clock (the tick's simulated time in lockstep)."""
        self._allowed(record, "write")
        w = self._gds.writer(record)
        if self.clock.kind != "realtime":
            w.stamp = self.clock.now_ns  # in real time the default, time.monotonic_ns, is the clock
        return w

    def ring_reader(self, ring: str, start: str = "now") -> RingReader:
        """A reader of ring ``ring`` with its own cursor (declared like a record)."""
        self._allowed(ring, "read")
        return self._gds.ring_reader(ring, start)

    def ring_writer(self, ring: str) -> RingWriter:
        """The writer of ring ``ring`` (declared as an output)."""
        self._allowed(ring, "write")
        return self._gds.ring_writer(ring)


class Node:
    """Base class of every cyclic process. Subclasses override :meth:`configure` and :meth:`cycle`."""

    #: The node's name; set by the runner from its :class:`~nasrem.runtime.spec.NodeSpec`.
    name: str = ""
    #: The type of the node's configuration (``ctx.config``), made from the run's typed sections by the
    #: node set (nasrem.config.nodes.node_config); None: the node takes whatever its spec carries.
    Config: ClassVar[type[Any] | None] = None

    @classmethod
    def declare(cls, config: Any) -> Ports:
        """What the node reads, writes and waits for under its configuration ``config``: its inputs
        (with their lockstep lags), watches, outputs and wake-ups (:class:`~nasrem.runtime.ports.Ports`).
        The node set's wiring is derived from these declarations."""
        raise NotImplementedError(f"{cls.__name__} declares no ports")

    def configure(self, ctx: NodeContext) -> None:
        """Allocate everything, validate ``ctx.config``, take readers and writers. Called once."""

    def cycle(self, tick: int, t_ns: int) -> None:
        """Do one cycle's work for base tick ``tick`` scheduled at ``t_ns`` [ns]. Must not allocate."""
        raise NotImplementedError(f"node {self.name!r} does not implement cycle()")

    def shutdown(self) -> None:
        """Release resources at the end (also after an error in ``cycle``)."""
