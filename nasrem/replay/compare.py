"""Where a replay's decisions differ from the recording's: every field of ``hist.sp`` and ``hist.servo``,
cycle by cycle.

:class:`ReplayComparison` reads the replay's (or re-simulation's) history rings as the run goes and
holds each sample against the recording's row of the same tick, field by field, bit for bit (NaN equal
to NaN of the same bits). It keeps the first differing cycle with its record and field, how many cycles
each field differs in, the per-joint torque differences (max and RMS), and the holds and SP faults that
appear or disappear. :meth:`summary` is the run summary's ``replay`` section.

Where the recording has the nodes' consumed inputs (``consumed.<node>``, every recording of
``nasrem run --record``), the replay logs its own, and the comparison holds each node's cycle against
the recorded one of the same tick: which producer tick of each input it consumed. In a real-time
recording that names each place where a node acted on another version of an input than the replay's
lockstep gives it (a late sample, a stale term), by node, input and cycle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.ring import RingReader
from nasrem.interfaces.recording import CONSUMED, STREAMS, Recording
from nasrem.interfaces.vocabulary import HoldReason, Mode
from nasrem.runtime import consumption

COMPARED = ("sp", "servo")  # the streams the node set produces (the sensors are the replay's input)
#: Fields that carry wall-clock time in a real-time run (the command's age, the executor's own tick next
#: to the sample's): they differ in any lockstep replay of a real-time recording, and decide nothing.
TIMING_FIELDS = {"servo": {"command_age_ns", "state_age_ns", "tick"}, "sp": set()}
#: A node whose first declared input is one of these computes from that sample: its cycles are compared
#: by it (SP from the arm's, the supports and the executor from SP's state).
SAMPLE_INPUTS = ("hw.sensors", "sp.joint_state")
#: The node whose history holds each compared record (its consumed inputs explain its differences first).
PRODUCER = {"hist.servo": "executor", "hist.sp": "sp"}
MAX_CONSUMED_DIFFERENCES = 200_000
#: How many ticks before a difference are searched for samples the recorded run skipped.
LATE_WINDOW = 50
READ_CHUNK = 4096


class ReplayComparison:
    """The replay against its recording (module docstring), for ticks in [``from_tick``, ``to_tick``]."""

    def __init__(self, rec: Recording, from_tick: int = 0, to_tick: int | None = None, mode: str = "replay") -> None:
        self.rec = rec
        self.mode = mode
        self.from_tick = from_tick
        self.to_tick = int(rec.ticks[-1]) if to_tick is None else to_tick
        self.readers: dict[str, RingReader] = {}
        self.compared = 0
        self.last_cycle = -1  # the newest servo cycle compared
        self.first: dict[str, Any] | None = None
        self.differing_cycles: dict[str, dict[str, int]] = {s: {} for s in COMPARED}
        self.missing = {s: 0 for s in COMPARED}  # samples of the replay the recording has no row for
        self.not_recorded: dict[str, set[str]] = {s: set() for s in COMPARED}  # fields it has none of
        dof = rec.streams["servo"]["tau"].shape[1]
        self.tau_max = np.zeros(dof)
        self.tau_sq = np.zeros(dof)
        self.tau_n = 0
        self.holds = {"recorded": 0, "replayed": 0, "appeared": 0, "disappeared": 0}
        self.hold_reasons: dict[str, dict[str, int]] = {"recorded": {}, "replayed": {}}
        self.sp_invalid = {"recorded": 0, "replayed": 0}
        # The first difference in a field that decides something (timing fields aside), and the replay's
        # support ages by tick (to tell a stale term from a late sample there).
        self.first_decision: dict[str, Any] | None = None
        n = rec.rows
        self._ages = np.full((n, 2), -1, dtype=np.int64)
        # The nodes' consumed inputs (not the arm's: in a replay the recording stands in for it).
        self.consumers = [s[len(CONSUMED) :] for s in rec.streams if s.startswith(CONSUMED) and s != CONSUMED + "arm"]
        # per node that computes from a sample: the field of that sample's tick (its first input's), and
        # the recorded row of the first cycle that took each sample
        self._sample_field: dict[str, str] = {}
        self._recorded_by_sample: dict[str, dict[int, int]] = {}
        for node in self.consumers:
            stream = CONSUMED + node
            names = rec.streams[stream].dtype.names or ()
            if len(names) < 2 or names[1][: -len(".seq")] not in SAMPLE_INPUTS:
                continue
            self._sample_field[stream] = field = names[1][: -len(".seq")] + ".tick"
            rows = np.flatnonzero(rec.present[stream])
            keys = rec.streams[stream][field][rows]
            _, first = np.unique(keys, return_index=True)
            self._recorded_by_sample[stream] = {int(keys[i]): int(rows[i]) for i in first if keys[i] >= 0}
        self._last_key: dict[str, int] = {}
        # every consumption difference (sample, node, input, recorded tick, replayed tick, recorded cycle)
        self._consumed_diffs: list[tuple[int, str, str, int, int, int]] = []
        self.consumption_readers: dict[str, RingReader] = {}
        self.consumed_compared = 0
        self.consumed_differing: dict[str, dict[str, int]] = {}
        self.first_consumed: dict[str, Any] | None = None

    def attach(self, gds: GlobalDataSystem) -> None:
        for stream in COMPARED:
            self.readers[stream] = gds.ring_reader(STREAMS[stream][0], start="oldest")
        self._bufs = {s: r.new_buffer(READ_CHUNK) for s, r in self.readers.items()}
        for node in self.consumers:
            ring = consumption.ring_name(node)
            if gds.layout.has(ring) and CONSUMED + node in self._recorded_by_sample:
                self.consumption_readers[node] = gds.ring_reader(ring, start="oldest")
                self._bufs[CONSUMED + node] = self.consumption_readers[node].new_buffer(READ_CHUNK)

    def drain(self) -> None:
        for stream, reader in self.readers.items():
            self._read_all(reader, self._bufs[stream], partial(self._compare, stream))
        for node, reader in self.consumption_readers.items():
            self._read_all(reader, self._bufs[CONSUMED + node], partial(self._compare_consumed, node))

    @staticmethod
    def _read_all(reader: RingReader, buf: np.ndarray, compare: Callable[[np.ndarray], None]) -> None:
        """Everything new in ``reader``'s ring, chunk by chunk, through ``compare``."""
        while True:
            n, _ = reader.read_new(buf)
            if n:
                compare(buf[:n])
            if n < len(buf):
                break

    def _compare_consumed(self, node: str, got: np.ndarray) -> None:
        """Node ``node``'s cycles of the replay against the recorded ones that computed from the same
        sample (its first input's producer tick: the tick of the arm's sample for SP, of SP's state for
        the supports and the executor; a real-time node's tick says only when it ran). For each sample,
        the first cycle that took it, and the producer tick of each other input it consumed (sequence
        numbers count publications, which a replay numbers otherwise)."""
        stream = CONSUMED + node
        if stream not in self._recorded_by_sample or got.dtype != self.rec.streams[stream].dtype:
            return  # (not a node that computes from a sample, or its inputs were declared otherwise then)
        first = self._sample_field[stream]
        want_by_sample = self._recorded_by_sample[stream]
        keys = got[first].astype(np.int64)
        new = np.ones(len(keys), dtype=bool)  # the first cycle of each sample (keys never decrease)
        new[1:] = keys[1:] != keys[:-1]
        new[0] = int(keys[0]) != self._last_key.get(node, -2)
        self._last_key[node] = int(keys[-1])
        keep = new & (keys >= self.from_tick) & (keys <= self.to_tick)
        got, keys = got[keep], keys[keep]
        rows = np.array([want_by_sample.get(int(k), -1) for k in keys], dtype=np.int64)
        got, keys, rows = got[rows >= 0], keys[rows >= 0], rows[rows >= 0]
        if not len(got):
            return
        want = self.rec.streams[stream][rows]
        self.consumed_compared += len(got)
        for name in got.dtype.names or ():
            if not name.endswith(".tick") or name in ("tick", first):
                continue
            differs = got[name] != want[name]
            count = int(differs.sum())
            if not count:
                continue
            record = name[: -len(".tick")]
            d = self.consumed_differing.setdefault(node, {})
            d[record] = d.get(record, 0) + count
            k = int(np.argmax(differs))
            diff = {
                "sample": int(keys[k]),
                "node": node,
                "input": record,
                "recorded_tick": int(want[name][k]),
                "replayed_tick": int(got[name][k]),
                "recorded_cycle": int(want["tick"][k]),
            }
            best = self.first_consumed
            if best is None or (diff["sample"], diff["node"]) < (best["sample"], best["node"]):
                self.first_consumed = diff
            for j in np.flatnonzero(differs)[: max(0, MAX_CONSUMED_DIFFERENCES - len(self._consumed_diffs))]:
                self._consumed_diffs.append(
                    (int(keys[j]), node, record, int(want[name][j]), int(got[name][j]), int(want["tick"][j]))
                )

    def _compare(self, stream: str, got: np.ndarray) -> None:
        key = STREAMS[stream][1]
        ticks = got[key].astype(np.int64)
        keep = (ticks >= self.from_tick) & (ticks <= self.to_tick)
        got, ticks = got[keep], ticks[keep]
        if not len(got):
            return
        idx = ticks - int(self.rec.ticks[0])
        inside = (idx >= 0) & (idx < self.rec.rows)
        ok = inside.copy()
        ok[inside] = self.rec.present[stream][idx[inside]]
        self.missing[stream] += int((~ok).sum())
        got, idx, ticks = got[ok], idx[ok], ticks[ok]
        if not len(got):  # (a real-time recording may have no row for any sample of this chunk)
            return
        want = self.rec.streams[stream][idx]
        if stream == "servo":
            self.compared += len(got)
            self.last_cycle = max(self.last_cycle, int(ticks[-1]))
            self._servo_figures(got, want)
            self._ages[idx, 0] = got["dynamics_age_ticks"]
            self._ages[idx, 1] = got["kinematics_age_ticks"]
        else:
            bad_now = ~got["valid"].astype(bool).all(axis=1) | ~got["wrist_valid"].astype(bool)
            bad_then = ~want["valid"].astype(bool).all(axis=1) | ~want["wrist_valid"].astype(bool)
            self.sp_invalid["replayed"] += int(bad_now.sum())
            self.sp_invalid["recorded"] += int(bad_then.sum())
        recorded = want.dtype.names or ()
        for name in got.dtype.names or ():
            if name not in recorded:  # (a recording by an earlier nasrem: a field it did not have)
                self.not_recorded[stream].add(name)
                continue
            a, b = np.ascontiguousarray(got[name]), np.ascontiguousarray(want[name])
            # bit for bit (a NaN equals a NaN of the same bits): the fields' bytes per cycle
            differs = (a.view(np.uint8).reshape(len(a), -1) != b.view(np.uint8).reshape(len(b), -1)).any(axis=1)
            count = int(differs.sum())
            if not count:
                continue
            d = self.differing_cycles[stream]
            d[name] = d.get(name, 0) + count
            k = int(np.argmax(differs))
            diff = {
                "cycle": int(ticks[k]),
                "t_s": round(int(ticks[k]) / float(self.rec.meta.get("rate_hz", 1000)), 4),
                "record": STREAMS[stream][0],
                "field": name,
                "recorded": np.asarray(b[k]).tolist(),
                "replayed": np.asarray(a[k]).tolist(),
            }
            if self.first is None or diff["cycle"] < self.first["cycle"]:
                self.first = diff
            decides = name not in TIMING_FIELDS[stream]
            if decides and (self.first_decision is None or diff["cycle"] < self.first_decision["cycle"]):
                self.first_decision = diff

    def _servo_figures(self, got: np.ndarray, want: np.ndarray) -> None:
        diff = got["tau"] - want["tau"]
        np.maximum(self.tau_max, np.abs(diff).max(axis=0), out=self.tau_max)
        self.tau_sq += (diff**2).sum(axis=0)
        self.tau_n += len(diff)
        held_now, held_then = got["mode"] == Mode.HOLD, want["mode"] == Mode.HOLD
        self.holds["replayed"] += int(held_now.sum())
        self.holds["recorded"] += int(held_then.sum())
        self.holds["appeared"] += int((held_now & ~held_then).sum())
        self.holds["disappeared"] += int((~held_now & held_then).sum())
        for which, rows, held in (("replayed", got, held_now), ("recorded", want, held_then)):
            for r in rows["hold_reason"][held]:
                name = HoldReason(int(r)).name.lower()
                self.hold_reasons[which][name] = self.hold_reasons[which].get(name, 0) + 1

    def summary(self) -> dict[str, Any]:
        identical = (
            self.first is None
            and self.compared > 0
            and not any(self.missing.values())
            and not any(self.not_recorded.values())
        )
        expected = self.to_tick - max(self.from_tick, int(self.rec.ticks[0])) + 1
        out: dict[str, Any] = {
            "mode": self.mode,
            "open_loop": self.mode == "replay",
            "identical": identical,
            "cycles_compared": self.compared,
            "cycles_expected": expected,
            "from_cycle": self.from_tick,
            "to_cycle": self.to_tick,
            "first_differing_cycle": None if self.first is None else self.first["cycle"],
            "first_difference": self.first,
            "differing_cycles": {s: d for s, d in self.differing_cycles.items() if d},
            "missing_samples": self.missing,
            "fields_not_recorded": {s: sorted(f) for s, f in self.not_recorded.items() if f},
            "max_abs_torque_difference_nm": [round(float(x), 9) for x in self.tau_max],
            "rms_torque_difference_nm": [
                round(math.sqrt(float(x) / self.tau_n), 9) if self.tau_n else None for x in self.tau_sq
            ],
            "holds": {**self.holds, "reasons": self.hold_reasons},
            "sp_invalid_samples": self.sp_invalid,
            "recorded_clock": self.rec.meta.get("clock"),
            "identical_decisions": self.first_decision is None and self.compared > 0,
            "first_differing_decision": self.first_decision,
            "attribution": self._attribution(),
            "consumed": self._consumed_summary(),
        }
        return out

    def _consumed_summary(self) -> dict[str, Any] | None:
        """The inputs consumed: None without them in the recording (or the replay)."""
        if not self.consumption_readers:
            return None
        return {
            "nodes": sorted(self.consumption_readers),
            "cycles_compared": self.consumed_compared,
            "identical": self.first_consumed is None and self.consumed_compared > 0,
            "first_difference": self.first_consumed,
            "differing_cycles": self.consumed_differing,
        }

    def _attribution(self) -> dict[str, Any] | None:
        """Why the first deciding field differs, from what the recording says of that cycle: a sample
        the recorded run skipped shortly before it (a late arm, SP or executor: SP then predicted over a
        longer gap, the executor ran on an older state), or a support's term of another age (a stale
        term) in the recorded cycle than in the replay's; else unexplained (e.g. a changed setting).
        Where the nodes' consumed inputs were recorded: first, the node that produced the differing
        record (the executor, SP) computing that sample from another version of an input than the
        replay's (the node, the input and its two ticks); after the skipped samples and the terms'
        ages, the latest such difference of any node before it."""
        d = self.first_decision
        if d is None:
            return None
        k = d["cycle"]
        i = k - int(self.rec.ticks[0])
        lo = max(int(-self.rec.ticks[0]), i - LATE_WINDOW)  # (from tick 0: only the arm has a row at -1)
        skipped = {s: [int(t) for t in self.rec.ticks[lo : i + 1][~self.rec.present[s][lo : i + 1]]] for s in STREAMS}
        skipped = {s: t for s, t in skipped.items() if t}
        servo = self.rec.streams["servo"]
        ages = {}
        if self.rec.present["servo"][i]:
            for j, term in enumerate(("dynamics", "kinematics")):
                recorded, replayed = int(servo[f"{term}_age_ticks"][i]), int(self._ages[i, j])
                if recorded != replayed:
                    ages[term] = {"recorded_age_ticks": recorded, "replayed_age_ticks": replayed}
        here = [c for c in self._consumed_diffs if c[0] == k and c[1] == PRODUCER.get(d["record"])]
        before = [c for c in self._consumed_diffs if c[0] <= k]
        consumed = _consumed_cause(here[0] if here else max(before) if before else None)
        if here and consumed is not None:
            cause = consumed["cause"]
        elif skipped:
            last = max(max(t) for t in skipped.values())
            where = ", ".join(sorted(STREAMS[s][0] for s, t in skipped.items() if last in t))
            cause = f"late sample: the recorded run has no {where} sample of tick {last}"
        elif ages:
            cause = "stale term: " + ", ".join(
                f"{t} {a['recorded_age_ticks']} ticks old in the recording, {a['replayed_age_ticks']} in the replay"
                for t, a in ages.items()
            )
        elif consumed is not None:
            cause = consumed["cause"]
        else:
            cause = "unexplained by timing (a changed setting, or a difference further back)"
        return {
            "cycle": k,
            "cause": cause,
            "skipped_ticks_before": skipped,
            "term_ages": ages,
            "consumed_before": consumed,
        }


def _consumed_cause(c: tuple[int, str, str, int, int, int] | None) -> dict[str, Any] | None:
    """A consumption difference as the attribution reports it, with its cause in words."""
    if c is None:
        return None
    sample, node, record, recorded, replayed, cycle = c
    kind = (
        "the recording's is older: a late producer, a stale term"
        if recorded < replayed
        else "the recording's is newer: its producer was ahead of the lockstep's"
    )
    return {
        "sample": sample,
        "node": node,
        "input": record,
        "recorded_tick": recorded,
        "replayed_tick": replayed,
        "recorded_cycle": cycle,
        "cause": (
            f"{node} computed sample {sample} from {record} of tick {recorded} in the recording (its cycle "
            f"{cycle}), of tick {replayed} in the replay ({kind})"
        ),
    }
