"""Which version of each input a node consumed, cycle by cycle (a recording's ``consumed.<node>`` streams).

In real time a node takes the newest value of each input when it reads it: a late producer leaves it an
older one, a late consumer skips some. What it decided on is therefore not the lockstep's. A node reads
its inputs through the readers its context opened (:meth:`~nasrem.runtime.node.NodeContext.reader`),
and each reader keeps the sequence number and producer tick of the last value it copied. Where the
layout has the node's ring ``hist.consumed.<node>`` (``nasrem run --record``), the runtime appends one
sample after each of the node's cycles: the cycle's tick and, for every declared input, the newest
value any of the node's readers of it has copied so far (``<record>.seq``, ``<record>.tick``: 0 and -1
before the first). It costs a node about 1.5 us per cycle for six inputs, and only where logged.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from nasrem.gds.layout import RingSpec
from nasrem.gds.record import RecordReader
from nasrem.gds.ring import RingWriter
from nasrem.runtime.ports import Ports

PREFIX = "hist.consumed."
#: Samples kept per node: 16 s at 1 kHz, far more than the recorder's 50 ms between drains.
CAPACITY = 1 << 14


def ring_name(node: str) -> str:
    """The ring of node ``node``'s consumed inputs."""
    return PREFIX + node


def input_records(ports: Ports) -> list[str]:
    """The records a node declared as inputs, in declaration order, each once."""
    return list(dict.fromkeys(i.record for i in ports.inputs))


def consumed_dtype(inputs: Iterable[str]) -> np.dtype:
    """One sample: the node's ``tick``, and per input record its ``<record>.seq`` and ``<record>.tick``
    (all int64, so a sample is a flat int64 vector)."""
    fields: list[tuple[str, str]] = [("tick", "i8")]
    for record in inputs:
        fields += [(f"{record}.seq", "i8"), (f"{record}.tick", "i8")]
    return np.dtype(fields)


def ring_specs(ports: dict[str, Ports]) -> list[RingSpec]:
    """The consumption rings of the nodes (name -> declared ports) that declare inputs."""
    return [
        RingSpec(
            ring_name(node), consumed_dtype(input_records(p)), CAPACITY, node, "the input versions each cycle consumed"
        )
        for node, p in ports.items()
        if p.inputs
    ]


class ConsumptionLog:
    """Appends a node's consumed input versions after each cycle (module docstring). Built after the
    node's ``configure``: readers it opens later do not count."""

    def __init__(self, ports: Ports, opened: dict[str, list[RecordReader]], writer: RingWriter) -> None:
        inputs = input_records(ports)
        self.readers = [list(opened.get(record, ())) for record in inputs]
        self.writer = writer
        self.values = np.zeros(1 + 2 * len(inputs), dtype=np.int64)
        self.sample = self.values.view(consumed_dtype(inputs))
        if self.sample.dtype != writer.dtype:
            raise ValueError(f"{writer.name}: the ring's inputs are not the node's declared ones")

    def after_cycle(self, tick: int) -> None:
        """The sample of the cycle of ``tick``."""
        v = self.values
        v[0] = tick
        j = 1
        for readers in self.readers:
            seq, cycle = 0, -1
            for r in readers:
                if r.last_seq > seq:
                    seq, cycle = r.last_seq, r.last_cycle
            v[j] = seq
            v[j + 1] = cycle
            j += 2
        self.writer.append(self.sample)
