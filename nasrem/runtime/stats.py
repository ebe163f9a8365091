"""Every node measures itself and publishes the numbers in its ``stats.<node>`` record.

* cycles, deadline misses (a cycle that did not finish before the next deadline; every grid tick
  skipped because of it counts), consecutive misses (current and max), early wake-ups,
* wake-up lateness (actual wake time - deadline; for a wake-up triggered by new upstream data, wake
  time - the ``t_ns`` of the newest upstream record, i.e. the upstream tick's scheduled time when the
  upstream passes its cycle's ``t_ns`` to ``publish``; in lockstep, the time spent waiting for the
  dependencies) and compute time (time inside ``cycle()``), each as a fixed
  histogram of :data:`HIST_BINS` log-spaced bins from :data:`HIST_MIN_NS` to :data:`HIST_MAX_NS`
  plus the exact maximum, so any reader computes percentiles (:func:`percentiles_from_histogram`),
* heartbeat (monotonic ns of the last publish), pid, state (:class:`NodeState`), restarts, the last
  tick done (-1 before the first one; lockstep nodes wait on it), and the last error as text.

The record is all 64-bit integers (plus the error text at the end), so the node updates its staging
copy through one ``memoryview`` of int64 words: a few tens of ns per counter, no allocation.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Iterable, Sequence
from enum import IntEnum

import numpy as np

from nasrem.gds.layout import RecordSpec
from nasrem.gds.record import RecordWriter
from nasrem.gds.status import Status

HIST_BINS = 64
HIST_MIN_NS = 1_000
HIST_MAX_NS = 100_000_000
#: Bin edges [ns]: bin i holds [edge i, edge i+1); bin 0 also holds everything below 1 µs and the
#: last bin everything above 100 ms (the exact maximum is kept separately).
HIST_EDGES_NS: tuple[float, ...] = tuple(
    HIST_MIN_NS * (HIST_MAX_NS / HIST_MIN_NS) ** (i / HIST_BINS) for i in range(HIST_BINS + 1)
)
_INNER_EDGES = [math.ceil(e) for e in HIST_EDGES_NS[1:HIST_BINS]]
ERROR_BYTES = 160


class NodeState(IntEnum):
    """Life cycle of a node process, as published in its stats record."""

    STARTING = 0
    CONFIGURING = 1
    READY = 2
    RUNNING = 3
    STOPPING = 4
    DONE = 5
    FAILED = 6


_INT_FIELDS = (
    "state",
    "pid",
    "restarts",
    "heartbeat_ns",
    "last_tick",
    "cycles",
    "misses",
    "consecutive_misses",
    "max_consecutive_misses",
    "early_wakeups",
    "lateness_max_ns",
    "compute_max_ns",
    "lateness_sum_ns",
    "compute_sum_ns",
    "period_ns",
    "lockstep",
    "gc_collections",
)

STATS_DTYPE = np.dtype(
    [(f, "<i8") for f in _INT_FIELDS]
    + [("lateness_hist", "<i8", (HIST_BINS,)), ("compute_hist", "<i8", (HIST_BINS,)), ("error", f"S{ERROR_BYTES}")]
)
_IDX = {f: STATS_DTYPE.fields[f][1] // 8 for f in _INT_FIELDS}  # type: ignore[index]
_LAT_HIST = STATS_DTYPE.fields["lateness_hist"][1] // 8  # type: ignore[index]
_COMP_HIST = STATS_DTYPE.fields["compute_hist"][1] // 8  # type: ignore[index]
_ERROR_OFF = STATS_DTYPE.fields["error"][1]  # type: ignore[index]


def stats_record_name(node_name: str) -> str:
    """``stats.<node>``."""
    return f"stats.{node_name}"


def stats_record_spec(node_name: str) -> RecordSpec:
    """The stats record of node ``node_name`` (writer: the node itself)."""
    return RecordSpec(
        stats_record_name(node_name),
        STATS_DTYPE,
        node_name,
        doc="cycle statistics of the node: counters, lateness/compute histograms [ns], heartbeat",
    )


def histogram_bin(value_ns: int) -> int:
    """The bin index of ``value_ns`` (0..HIST_BINS-1)."""
    return bisect.bisect_right(_INNER_EDGES, value_ns)


def percentiles_from_histogram(
    counts: Sequence[int] | np.ndarray,
    qs: Iterable[float] = (50.0, 99.0, 99.9),
    max_ns: float | None = None,
) -> dict[float, float]:
    """Percentiles [ns] of a stats histogram, interpolated log-linearly inside the bin.

    Args:
        counts: the :data:`HIST_BINS` bin counts.
        qs: percentiles in percent.
        max_ns: the exact maximum, which caps the estimates (the top bin is open-ended).

    Returns ``{q: value_ns}``; NaN for every q if the histogram is empty. Resolution is one bin
    (a factor 10**(5/64) ≈ 1.2, i.e. ±10 %).
    """
    c = np.asarray(counts, dtype=np.float64)
    if c.shape != (HIST_BINS,):
        raise ValueError(f"expected {HIST_BINS} histogram bins, got shape {c.shape}")
    total = float(c.sum())
    out: dict[float, float] = {}
    cum = np.cumsum(c)
    for q in qs:
        if total <= 0:
            out[q] = math.nan
            continue
        target = q / 100.0 * total
        i = int(np.searchsorted(cum, target, side="left"))
        i = min(i, HIST_BINS - 1)
        prev = float(cum[i - 1]) if i > 0 else 0.0
        frac = 0.0 if c[i] == 0 else min(max((target - prev) / c[i], 0.0), 1.0)
        lo, hi = HIST_EDGES_NS[i], HIST_EDGES_NS[i + 1]
        value = frac * hi if i == 0 else lo * (hi / lo) ** frac
        if max_ns is not None and max_ns > 0:
            value = min(value, float(max_ns))
        out[q] = value
    return out


def summarize(stats: np.ndarray) -> dict[str, float | int | str]:
    """A flat summary of one stats value (cycles, misses, p50/p99/p999/max lateness and compute [µs])."""
    s = stats.reshape(()) if stats.shape else stats
    lat = percentiles_from_histogram(s["lateness_hist"], max_ns=float(s["lateness_max_ns"]))
    comp = percentiles_from_histogram(s["compute_hist"], max_ns=float(s["compute_max_ns"]))
    out: dict[str, float | int | str] = {f: int(s[f]) for f in _INT_FIELDS}
    out["state_name"] = NodeState(int(s["state"])).name if int(s["state"]) in NodeState._value2member_map_ else "?"
    out["error"] = bytes(s["error"].item()).rstrip(b"\0").decode("utf-8", "replace")
    for key, pct, mx in (("lateness", lat, s["lateness_max_ns"]), ("compute", comp, s["compute_max_ns"])):
        out[f"{key}_p50_us"] = pct[50.0] / 1e3
        out[f"{key}_p99_us"] = pct[99.0] / 1e3
        out[f"{key}_p999_us"] = pct[99.9] / 1e3
        out[f"{key}_max_us"] = int(mx) / 1e3
    return out


class CycleStats:
    """The node-side accumulator behind ``stats.<node>``: update per cycle, publish, no allocation."""

    def __init__(self, writer: RecordWriter) -> None:
        if writer.dtype != STATS_DTYPE:
            raise ValueError(f"record {writer.name!r} does not have the stats dtype")
        self._w = writer
        self.value = writer.value
        self._words = writer.value.data.cast("B").cast("q")
        self._bytes = writer.value.data.cast("B")

    def load(self, previous: np.ndarray) -> None:
        """Start from a previous value of the record (after a restart: counters continue)."""
        self.value[...] = previous

    def set(self, field: str, value: int) -> None:
        """Set one integer field (not for the hot path: looks the field up by name)."""
        self._words[_IDX[field]] = value

    def get(self, field: str) -> int:
        """One integer field of the staging value."""
        return self._words[_IDX[field]]

    def set_state(self, state: int) -> None:
        """Set :class:`NodeState`."""
        self._words[_IDX["state"]] = state

    def set_error(self, message: str) -> None:
        """Store a one-line error (truncated to the field size)."""
        raw = message.encode("utf-8", "replace")[: ERROR_BYTES - 1]
        self._bytes[_ERROR_OFF : _ERROR_OFF + ERROR_BYTES] = raw.ljust(ERROR_BYTES, b"\0")

    def record_cycle(self, lateness_ns: int, compute_ns: int, misses: int, early: bool) -> None:
        """Account one cycle: its lateness and compute time [ns] and the ticks it made us skip."""
        w = self._words
        w[_IDX["cycles"]] += 1
        if lateness_ns < 0:
            lateness_ns = 0
        w[_LAT_HIST + bisect.bisect_right(_INNER_EDGES, lateness_ns)] += 1
        w[_COMP_HIST + bisect.bisect_right(_INNER_EDGES, compute_ns)] += 1
        w[_IDX["lateness_sum_ns"]] += lateness_ns
        w[_IDX["compute_sum_ns"]] += compute_ns
        if lateness_ns > w[_IDX["lateness_max_ns"]]:
            w[_IDX["lateness_max_ns"]] = lateness_ns
        if compute_ns > w[_IDX["compute_max_ns"]]:
            w[_IDX["compute_max_ns"]] = compute_ns
        if early:
            w[_IDX["early_wakeups"]] += 1
        if misses:
            w[_IDX["misses"]] += misses
            c = w[_IDX["consecutive_misses"]] + misses
            w[_IDX["consecutive_misses"]] = c
            if c > w[_IDX["max_consecutive_misses"]]:
                w[_IDX["max_consecutive_misses"]] = c
        else:
            w[_IDX["consecutive_misses"]] = 0

    def publish(self, last_tick: int, now_ns: int | None = None) -> None:
        """Publish with ``last_tick`` as the record's cycle and ``now_ns`` as heartbeat [ns, monotonic]."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        w = self._words
        w[_IDX["heartbeat_ns"]] = now
        w[_IDX["last_tick"]] = last_tick
        self._w.publish(last_tick, Status.OK, now)
