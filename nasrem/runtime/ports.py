"""A node's contract with the rest of the node set: what it reads, writes and waits for.

Each node class declares its :class:`Ports` (:meth:`nasrem.runtime.node.Node.declare`), as
ros2_control's controllers declare their state and command interfaces; everything else is derived
from the declarations: the layout's one writer per record, the lockstep plan (the ``inputs`` with
their lags, :mod:`nasrem.runtime.lockstep`) and the real-time wake-ups (``wake_on``). The runtime
hands a node only the readers and writers it declared (:class:`~nasrem.runtime.node.NodeContext`):
opening anything else fails at start-up, naming the node and the record, so a lockstep run is
deterministic by construction.

Three kinds of read:

* ``inputs``: records the node reads each cycle in step with their producer: in lockstep, before
  tick k, the producer has completed the tick ``k - lag`` the reader needs, and does not overwrite it
  before the reader is done (:class:`~nasrem.runtime.schedule.Input`).
* ``watches``: records read as their newest value, without waiting: those written from outside the
  node set (``nasrem set`` requests, the soak's fault injection, ``nasrem teleop``'s device), and every
  record for a node that writes nothing the node set reads (an observer such as the viewer). A node
  that writes records may not watch one written by another node: in lockstep the value it saw would
  depend on the scheduling (:func:`check_watches`).
* a node's own outputs, which it may read back (a restarted executor reads its last set point).
"""

from __future__ import annotations

import fnmatch
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from nasrem.errors import ConfigError
from nasrem.runtime.schedule import Input


@dataclass(frozen=True)
class Ports:
    """What a node reads, writes and waits for (see the module docstring).

    Attributes:
        inputs: records read in step with their producer, each with its lag [base ticks].
        watches: records read as their newest value (written outside the node set, or by an observer).
        outputs: records and rings the node writes (it is their one writer).
        wake_on: real time only: records whose publication starts the node's cycle early.
        wake_on_any: real time only: records any one of whose publication starts the cycle early.
        release_on_publish: lockstep only: outputs (records) the node publishes at most once per cycle,
            stamped with the cycle's tick, whose readers may start their tick as soon as the record is
            published rather than when this node's whole cycle ends (the servo chain's hand-offs:
            the arm's sample, SP's joint state, the executor's command). The runner refuses a cycle
            that publishes one of them twice.
    """

    inputs: Sequence[Input] = ()
    watches: Sequence[str] = ()
    outputs: Sequence[str] = ()
    wake_on: Sequence[str] = ()
    release_on_publish: Sequence[str] = ()
    wake_on_any: Sequence[str] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "inputs", tuple(self.inputs))
        for key in ("watches", "outputs", "wake_on", "release_on_publish", "wake_on_any"):
            value = getattr(self, key)
            if isinstance(value, str):
                raise ConfigError(f"ports.{key}", f"{key} is a list of record names, not a string")
            object.__setattr__(self, key, tuple(value))
        both = {i.record for i in self.inputs} & set(self.watches)
        if both:
            raise ConfigError("ports", f"{', '.join(sorted(both))}: declared both as input and as watch")
        stray = set(self.release_on_publish) - set(self.outputs)
        if stray:
            raise ConfigError("ports.release_on_publish", f"{', '.join(sorted(stray))}: not among the outputs")

    @property
    def readable(self) -> frozenset[str]:
        """Every record the node may open a reader of (a watch ``prefix.*`` stands for a family of
        records, such as the runtime's ``stats.*`` or every ``*.ack``)."""
        wakes = set(self.wake_on) | set(self.wake_on_any)
        return frozenset({i.record for i in self.inputs} | set(self.watches) | wakes | set(self.outputs))

    def may_read(self, record: str) -> bool:
        """Whether the node declared ``record`` among what it reads."""
        names = self.readable
        return record in names or any("*" in n and fnmatch.fnmatchcase(record, n) for n in names)

    def may_write(self, record: str) -> bool:
        """Whether the node declared ``record`` among its outputs."""
        return record in self.outputs


def record_writers(declared: Mapping[str, Ports], external: Mapping[str, str]) -> dict[str, str]:
    """Record name -> its one writer, from the nodes' declared outputs and the writers outside the
    node set (``external``: record -> process); raises :class:`ConfigError` for a record declared by
    two writers."""
    writers = dict(external)
    for node, ports in declared.items():
        for record in ports.outputs:
            other = writers.get(record)
            if other is not None and other != node:
                raise ConfigError("ports.outputs", f"record {record!r} is declared by both {other} and {node}")
            writers[record] = node
    return writers


def check_watches(
    declared: Mapping[str, Ports], writers: Mapping[str, str], planned: Iterable[str], gateways: Iterable[str] = ()
) -> None:
    """Refuse a watch that would make a lockstep run depend on scheduling: a node that writes records
    watching one written by a node of the lockstep plan (``planned``); it must declare an input.

    ``gateways``: nodes that relay input from outside the node set (clients' commands), which arrives
    when it arrives whatever the schedule: their outputs are watched like a record written outside the
    node set, and what they watch is their own affair."""
    in_plan = set(planned) - set(gateways)
    for node, ports in declared.items():
        if not ports.outputs or node in gateways:
            continue  # an observer: what it reads changes nothing the node set computes
        for record in ports.watches:
            writer = writers.get(record)
            if writer in in_plan and writer != node:
                raise ConfigError(
                    f"ports.{node}.watches",
                    f"{node} watches {record!r}, written by node {writer}: declare it as an input with a lag",
                )
