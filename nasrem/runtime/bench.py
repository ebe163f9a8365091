"""How punctually a process wakes at an absolute deadline, three ways, measured side by side.

* ``clock_nanosleep``: absolute ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` to the deadline.
* ``nanosleep + spin``: the same to ``spin_ns`` before it, then a busy-wait (the runtime's default).
* ``time.sleep + spin``: ``time.sleep`` toward the target minus the spin, then a busy-wait.

Each runs ``n`` cycles on a 1 ms grid with the timer slack at 1 ns; lateness = wake - deadline. The
CPU column is the process CPU time per cycle (the cost of spinning).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from nasrem.runtime import rt


def _run(kind: str, n: int, period_ns: int, spin_ns: int) -> dict[str, float]:
    late = np.empty(n, dtype=np.int64)
    cpu0 = time.process_time_ns()
    t = time.monotonic_ns() + period_ns
    for i in range(n):
        if kind == "clock_nanosleep":
            rt.sleep_until(t, 0)
        elif kind == "nanosleep+spin":
            rt.sleep_until(t, spin_ns)
        else:
            remaining = t - spin_ns - time.monotonic_ns()
            if remaining > 0:
                time.sleep(remaining * 1e-9)
            while time.monotonic_ns() < t:
                pass
        late[i] = time.monotonic_ns() - t
        t += period_ns
    cpu = (time.process_time_ns() - cpu0) / n
    return {
        "p50_us": float(np.percentile(late, 50)) / 1e3,
        "p99_us": float(np.percentile(late, 99)) / 1e3,
        "max_us": float(late.max()) / 1e3,
        "cpu_per_cycle_us": cpu / 1e3,
    }


def bench_sleep(n: int = 1000, period_ns: int = 1_000_000, spin_ns: int = 50_000) -> dict[str, Any]:
    """Lateness [µs] and CPU per cycle [µs] of the three ways, interleaved in blocks of 100 cycles."""
    rt.set_timer_slack(1)
    kinds = ("clock_nanosleep", "nanosleep+spin", "time.sleep+spin")
    parts: dict[str, list[dict[str, float]]] = {k: [] for k in kinds}
    block = 100
    for _ in range(max(1, n // block)):
        for k in kinds:
            parts[k].append(_run(k, block, period_ns, spin_ns))
    out: dict[str, Any] = {}
    for k in kinds:
        rows = parts[k]
        out[k] = {key: float(np.median([r[key] for r in rows])) for key in rows[0]}
        out[k]["max_us"] = max(r["max_us"] for r in rows)
    out["spin_ns"] = spin_ns
    return out


def format_sleep_table(report: dict[str, Any]) -> str:
    """The sleep report as a table."""
    lines = [
        f"wake-up lateness on a 1 ms grid (spin {report['spin_ns'] / 1e3:g} µs; medians of 100-cycle blocks)",
        f"{'method':<20}{'p50 [µs]':>10}{'p99 [µs]':>10}{'max [µs]':>10}{'CPU/cycle [µs]':>16}",
    ]
    for k in ("clock_nanosleep", "nanosleep+spin", "time.sleep+spin"):
        r = report[k]
        lines.append(
            f"{k:<20}{r['p50_us']:>10.1f}{r['p99_us']:>10.1f}{r['max_us']:>10.1f}{r['cpu_per_cycle_us']:>16.1f}"
        )
    return "\n".join(lines)
