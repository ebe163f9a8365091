"""A real-time recording replayed input by input: every node fed the versions it consumed then.

In a lockstep replay each node takes the lockstep's version of each input; in the recorded real-time run
it took whatever was newest when it read (:mod:`nasrem.runtime.consumption` logged which). Here the node
set runs in this process, and each node runs the cycles it ran then, at their ticks, with every reader
of a declared input pinned to the version its recorded cycle consumed: the value that producer published
with that tick in this replay (a store keeps every published version), the arm's from the recording.
A cycle runs once every version it needs is in the store; the recorded run's causality guarantees an
order exists (a node consumed only what was published before it read). The executor's two readings of
the wall clock (its sample's age when judged and when commanded: what its overload supervisor decides on)
are the recorded ones. With the recorded configuration every field comes out as recorded, bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from nasrem.gds.record import _T_NS, ReadMeta, RecordReader, RecordWriter
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.recording import CONSUMED, Recording

_NO_DATA = Status.NO_DATA


class VersionStore:
    """Every value published in this process, by record and producer tick (the last one of a tick): while
    it is open, ``RecordWriter.publish`` keeps a copy of each (:meth:`close` restores it)."""

    def __init__(self) -> None:
        self.values: dict[tuple[str, int], tuple[int, int, bytes]] = {}  # -> (status, t_ns, bytes)
        self.seqs: dict[tuple[str, int], int] = {}
        self.ticks: dict[str, list[int]] = {}
        self._original = RecordWriter.publish
        store = self

        def publish(w: RecordWriter, cycle: int, status: int = 0, t_ns: int | None = None) -> int:
            seq = store._original(w, cycle, status, t_ns)
            store.keep(w.name, int(cycle), int(status), int(w._q[_T_NS]), bytes(w._src), seq)
            return seq

        RecordWriter.publish = publish  # type: ignore[method-assign,assignment]

    def keep(self, record: str, tick: int, status: int, t_ns: int, raw: bytes, seq: int = 0) -> None:
        """A version of ``record``, published with producer tick ``tick``."""
        if (record, tick) not in self.values:
            self.ticks.setdefault(record, []).append(tick)
        self.values[(record, tick)] = (status, t_ns, raw)
        self.seqs[(record, tick)] = seq

    def newest_before(self, record: str, tick: int) -> tuple[int, int]:
        """(seq, tick) of the newest version of ``record`` with a producer tick at most ``tick``; (0, -1):
        none."""
        for t in reversed(self.ticks.get(record, ())):
            if t <= tick:
                return self.seqs[(record, t)] or 1, t
        return 0, -1

    def prune(self, before: int) -> None:
        """Forget the versions older than producer tick ``before``, but each record's newest one of them
        (a record published rarely, e.g. ``td.params``, is consumed long after)."""
        for record, ticks in self.ticks.items():
            old = [t for t in ticks if t < before]
            if len(old) <= 1:
                continue
            keep = max(old)
            for t in old:
                if t != keep:
                    del self.values[(record, t)], self.seqs[(record, t)]
            self.ticks[record] = [t for t in ticks if t >= before or t == keep]

    def close(self) -> None:
        RecordWriter.publish = self._original  # type: ignore[method-assign]


class PinnedReader:
    """Makes ``reader`` serve a pinned version (seq and producer tick of the recording) while set."""

    def __init__(self, reader: RecordReader, store: VersionStore) -> None:
        self.reader, self.store = reader, store
        self.seq, self.tick = 0, -1
        reader.seq = self._seq  # type: ignore[method-assign]
        reader.cycle = self._cycle  # type: ignore[method-assign]
        reader.read = self._read  # type: ignore[method-assign]
        reader.status = self._status  # type: ignore[method-assign]

    def pin(self, seq: int, tick: int) -> None:
        self.seq, self.tick = seq, tick

    def _seq(self) -> int:
        return self.seq

    def _cycle(self) -> int:
        return self.tick if self.seq else -1

    def _status(self) -> int:
        if not self.seq:
            return _NO_DATA
        return self.store.values[(self.reader.name, self.tick)][0]

    def _read(self, out: np.ndarray, meta: ReadMeta | None = None) -> ReadMeta:
        m = self.reader.meta if meta is None else meta
        m.consistent, m.retries = True, 0
        m.seq = self.seq
        if not self.seq:
            m.cycle, m.t_ns, m.status = -1, 0, _NO_DATA
            return m
        status, t_ns, raw = self.store.values[(self.reader.name, self.tick)]
        out.reshape(-1).view(np.uint8)[:] = np.frombuffer(raw, dtype=np.uint8)
        m.cycle, m.t_ns, m.status = self.tick, t_ns, status
        self.reader.last_seq, self.reader.last_cycle = self.seq, self.tick
        return m


Cycle = tuple[int, int, str, dict[str, tuple[int, int]]]  # (tick, rank in the tick, node, input -> (seq, tick))


def replay_as_consumed(
    rec: Recording,
    cfg: dict[str, Any],
    to_tick: int,
    rate: float = 0.0,
    every: Callable[[InProcessNodeSet], None] | None = None,
) -> tuple[InProcessNodeSet, dict[str, Any]]:
    """Run the recording's node cycles up to ``to_tick`` with their consumed inputs (module docstring);
    ``cfg`` names the replay source as the arm (it publishes the recorded sensors, sets and inputs at
    their ticks), ``rate`` paces it (0: as fast as it goes), ``every`` is called with the node set every
    ``CHUNK`` ticks (to read its histories before they lap). Returns the node set (its segment holds the
    replay's histories; the caller closes it) and what the replay did: node cycles run, and the pinned
    versions no producer of the replay published (a changed setting may leave one out: the cycle then
    took the newest before it)."""
    store = VersionStore()
    try:
        ns = InProcessNodeSet(cfg, "lockstep")
    except BaseException:
        store.close()
        raise
    try:
        figures = _run(rec, ns, store, to_tick, rate, every)
    except BaseException:
        ns.close()
        raise
    finally:
        store.close()
    return ns, figures


#: Ticks between two calls of ``every`` (and prunings of the store).
CHUNK = 1000
#: Versions older than this many ticks before the oldest cycle still to run are forgotten (but each
#: record's newest): a node that consumed an older one held anyway (its terms were stale).
KEEP_TICKS = 2000


Pins = dict[str, dict[str, list[PinnedReader]]]  # node -> input record -> its readers


def _cycles(rec: Recording, ns: InProcessNodeSet, store: VersionStore, to_tick: int) -> tuple[list[Cycle], Pins]:
    """Every node cycle to run, in tick order: the recorded ones of the nodes with inputs (with their
    pins), the arm's (the replay source's) at every tick first in it, and the input-less nodes' at
    their schedule's ticks."""
    rank = {spec.name: k for k, (spec, _, _) in enumerate(ns.nodes)}
    cycles: list[Cycle] = []
    pinned: Pins = {}
    for spec, _node, _ck in ns.nodes:
        stream = CONSUMED + spec.name
        name = spec.name
        if name == "arm":
            cycles += [(tick, -1, name, {}) for tick in range(to_tick + 1)]
            continue
        if stream not in rec.streams or not spec.ports or not spec.ports.inputs:
            cycles += [(tick, rank[name], name, {}) for tick in range(to_tick + 1) if ns.plan.nodes[name].due(tick)]
            continue
        rows = rec.streams[stream]
        inputs = [n[: -len(".seq")] for n in rows.dtype.names or () if n.endswith(".seq")]
        opened = ns.contexts[name].opened
        pinned[name] = {r: [PinnedReader(x, store) for x in opened.get(r, ())] for r in inputs}
        for i in np.flatnonzero(rec.present[stream]):
            tick = int(rec.ticks[i])
            if tick > to_tick:
                break
            row = rows[i]
            cycles.append((tick, rank[name], name, {r: (int(row[f"{r}.seq"]), int(row[f"{r}.tick"])) for r in inputs}))
    cycles.sort(key=lambda c: (c[0], c[1]))
    return cycles, pinned


def _run(
    rec: Recording,
    ns: InProcessNodeSet,
    store: VersionStore,
    to_tick: int,
    rate: float,
    every: Callable[[InProcessNodeSet], None] | None,
) -> dict[str, Any]:
    # The arm's samples, all of them from the start: SP never waits for the source.
    sensors, present = rec.streams["sensors"], rec.present["sensors"]
    for i in np.flatnonzero(present):
        store.keep(
            "hw.sensors", int(rec.ticks[i]), int(Status.OK), int(sensors["t_sample_ns"][i]), sensors[i].tobytes()
        )
    cycles, pinned = _cycles(rec, ns, store, to_tick)
    nodes = {spec.name: (node, ck) for spec, node, ck in ns.nodes}
    ages = _recorded_ages(rec)
    if "executor" in nodes:
        executor = nodes["executor"][0]
        fed: list[int] = []
        executor._sample_age_ns = lambda t_sample_ns: fed.pop(0) if fed else 0  # type: ignore[attr-defined]
    queues: dict[str, list[Cycle]] = {}
    for c in cycles:
        queues.setdefault(c[2], []).append(c)
    cursor = dict.fromkeys(queues, 0)
    pace_ns = round(ns.base_ns / rate) if rate > 0 else 0
    t0 = time.monotonic_ns()
    unmet = 0
    next_chunk = CHUNK
    for _ in range(len(cycles)):
        heads = [q[cursor[n]] for n, q in queues.items() if cursor[n] < len(q)]
        oldest = min(c[0] for c in heads)
        ready = [c for c in heads if _ready(c, store, oldest)]
        if ready:
            tick, _, name, pins = min(ready, key=lambda c: (c[0], c[1]))
        else:  # a pinned version nobody published (a changed setting): the earliest takes the newest before
            tick, _, name, pins = min(heads, key=lambda c: (c[0], c[1]))
            missing = {r: (seq, t) for r, (seq, t) in pins.items() if seq and (r, t) not in store.values}
            unmet += len(missing)
            pins = {**pins, **{r: store.newest_before(r, t) for r, (_, t) in missing.items()}}
        for r, (seq, t) in pins.items():
            for p in pinned[name][r]:
                p.pin(seq, t)
        node, ck = nodes[name]
        ck.t_ns = tick * ns.base_ns
        if name == "arm":
            if pace_ns and (wait := t0 + (tick + 1) * pace_ns - time.monotonic_ns()) > 0:
                time.sleep(wait * 1e-9)
            if tick >= next_chunk:
                store.prune(oldest - KEEP_TICKS)
                if every is not None:
                    every(ns)
                next_chunk += CHUNK
        if name == "executor":
            fed[:] = ages.get(tick, ())
        node.cycle(tick, ck.t_ns)
        cursor[name] += 1
    if every is not None:
        every(ns)
    return {"node_cycles": len(cycles), "unmet_pins": unmet}


def _recorded_ages(rec: Recording) -> dict[int, tuple[int, int]]:
    """Per executor cycle tick that computed a command, the sample's two recorded ages [ns]: when it was
    judged (the law's state-age margin) and when its command was published (the overload supervisor's
    latency): the wall-clock readings the executor's decisions depend on."""
    servo, present = rec.streams["servo"], rec.present["servo"]
    if "state_age_ns" not in (servo.dtype.names or ()):
        return {}
    rows = np.flatnonzero(present)
    return {
        int(t): (int(a), int(c))
        for t, a, c in zip(servo["tick"][rows], servo["state_age_ns"][rows], servo["command_age_ns"][rows], strict=True)
    }


def _ready(c: Cycle, store: VersionStore, oldest: int) -> bool:
    """Whether cycle ``c`` may run: every version it consumed is published; the arm's tick (it publishes
    the recorded sets and inputs of the tick) once every earlier tick's cycles have run."""
    if c[2] == "arm":
        return c[0] <= oldest
    return all(seq == 0 or (r, tick) in store.values for r, (seq, tick) in c[3].items())
