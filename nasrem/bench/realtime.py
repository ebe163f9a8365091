"""The node set in real time beside ``cyclictest`` and a bare Python sleep loop: wake-up lateness, misses,
sensor-to-torque latency, compute time."""

from __future__ import annotations

import contextlib
import copy
import math
import multiprocessing
import os
import re
import shutil
import subprocess
import time
from typing import Any

import numpy as np

from nasrem.bench.goals import SERVO_CHAIN
from nasrem.bench.machine import _pct, _spread
from nasrem.nodeset import servo_period_ns
from nasrem.runtime import rt
from nasrem.runtime.supervisor import Health, Supervisor


# -- the node set, real time, with cyclictest ------------------------------------------------------
def _sleep_loop_main(n: int, period_ns: int, conn: Any) -> None:
    """A bare Python absolute-deadline sleep loop (``clock_nanosleep``, no spin), lateness [ns]."""
    rt.set_timer_slack(1)
    late = np.empty(n, dtype=np.int64)
    t = time.monotonic_ns() + period_ns
    for i in range(n):
        rt.sleep_until(t, 0)
        late[i] = time.monotonic_ns() - t
        t += period_ns
    conn.send(late)
    conn.close()


class _SleepLoop:
    """The bare Python sleep loop in a process of its own (started with ``spawn``)."""

    def __init__(self, n: int, period_ns: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.parent, child = ctx.Pipe()
        self.p = ctx.Process(target=_sleep_loop_main, args=(n, period_ns, child), daemon=True)
        self.p.start()

    def result(self, timeout_s: float) -> dict[str, float] | None:
        try:
            if not self.parent.poll(timeout_s):
                return None
            late = np.asarray(self.parent.recv(), dtype=float) / 1e3
        finally:
            self.p.join(5.0)
            if self.p.is_alive():
                self.p.kill()
        return {
            "samples": int(late.size),
            "p50_us": round(_pct(late, 50), 1),
            "p99_us": round(_pct(late, 99), 1),
            "max_us": round(float(late.max()), 1),
            "over_1ms": int((late > 1000).sum()),
        }


def cyclictest_command(loops: int, interval_us: int, priority: int, max_us: int = 20000) -> list[str] | None:
    """The cyclictest command line (None if rt-tests is not installed)."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    cmd = [exe, "-q", "-t1", f"-i{interval_us}", f"-l{loops}", f"-h{max_us}", "-m"]
    if priority > 0:
        cmd.append(f"-p{priority}")
    return cmd


def parse_cyclictest(text: str) -> dict[str, float] | None:
    """p50 / p99 / max [µs] and the samples from cyclictest's ``-h`` histogram output."""
    counts: dict[int, int] = {}
    overflow = 0
    maximum = None
    for line in text.splitlines():
        m = re.match(r"^(\d{6})\s+(\d+)", line)
        if m:
            counts[int(m.group(1))] = int(m.group(2))
        elif line.startswith("# Histogram Overflows:"):
            overflow = int(line.split(":")[1].split()[0])
        elif line.startswith("# Max Latencies:"):
            maximum = int(line.split(":")[1].split()[0])
    total = sum(counts.values()) + overflow
    if not total:
        return None
    bins = np.array(sorted(counts))
    c = np.cumsum([counts[b] for b in bins])

    def q(p: float) -> float:
        i = int(np.searchsorted(c, p / 100 * total))
        return float(bins[i]) if i < len(bins) else float(maximum or bins[-1])

    return {
        "samples": int(total),
        "p50_us": q(50),
        "p99_us": q(99),
        "max_us": float(maximum if maximum is not None else bins[-1]),
        "over_1ms": int(sum(v for k, v in counts.items() if k > 1000) + overflow),
    }


def bench_realtime(
    cfg: dict[str, Any], duration_s: float, repeats: int, with_cyclictest: bool = True
) -> dict[str, Any]:
    """The node set in real time with cyclictest and a bare Python sleep loop alongside, repeated.

    cyclictest and the sleep loop start when the node set is up (first supervisor poll) and run for
    ``duration_s`` at the servo period, so all three see the same load.
    """
    from nasrem.run import run
    from nasrem.run.preflight import measure_chain_cost

    period_ns = servo_period_ns(cfg)
    loops = max(100, round(duration_s * 1e9 / period_ns * 0.9))
    prio = int(cfg["servo"]["realtime_priority"])
    cmd = cyclictest_command(loops, period_ns // 1000, prio) if with_cyclictest else None
    alone = None
    if cmd is not None:
        alone_loops = max(100, round(min(5.0, duration_s / 2) * 1e9 / period_ns))
        alone_cmd = cyclictest_command(alone_loops, period_ns // 1000, prio)
        assert alone_cmd is not None
        with contextlib.suppress(OSError, subprocess.SubprocessError):
            done = subprocess.run(alone_cmd, capture_output=True, text=True, timeout=alone_loops * period_ns / 1e9 + 30)
            alone = parse_cyclictest(done.stdout)
    # The start-up budget's own measure of this host (the chain's compute in one process), beside the
    # real-time figures it stands for; the runs themselves start without the budget's verdict.
    chain = measure_chain_cost(cfg)
    runs = []
    for _ in range(repeats):
        c = copy.deepcopy(cfg)
        c["clock"] = "realtime"
        c["servo"]["startup_budget"] = False
        started: dict[str, Any] = {}

        def on_poll(sup: Supervisor, mon: Any, health: Health, _started: dict[str, Any] = started) -> None:
            if "t" in _started or mon.last_tick < 0:
                return
            _started["t"] = time.monotonic()
            if cmd is not None:
                _started["ct"] = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            _started["loop"] = _SleepLoop(loops, period_ns)

        s = run(c, duration_s + 1.0, quiet=True, on_poll=on_poll)
        ct = None
        ct_error = None
        proc = started.get("ct")
        if proc is not None:
            try:
                out, err = proc.communicate(timeout=duration_s + 30)
                ct = parse_cyclictest(out)
                if ct is None:
                    ct_error = (err or out).strip()[:200] or f"exit code {proc.returncode}"
            except subprocess.TimeoutExpired:
                proc.kill()
                ct_error = "cyclictest did not finish"
        loop = started["loop"].result(duration_s + 30) if "loop" in started else None
        ex = s["nodes"].get("executor", {})
        runs.append(
            {
                "executor_lateness_us": ex.get("lateness_us"),
                "executor_miss_rate": ex.get("miss_rate"),
                "executor_max_consecutive_misses": ex.get("max_consecutive_misses"),
                "sensor_to_torque_us": s["latency_us"]["sensor_to_torque"],
                "nodes": {
                    k: {
                        "compute_p50_us": v["compute_us"]["p50"],
                        "compute_p99_us": v["compute_us"]["p99"],
                        "lateness_p99_us": v["lateness_us"]["p99"],
                        "miss_rate": v["miss_rate"],
                        "max_consecutive_misses": v["max_consecutive_misses"],
                    }
                    for k, v in s["nodes"].items()
                },
                "cyclictest": ct,
                "cyclictest_error": ct_error,
                "python_sleep_loop": loop,
                "exit_code": s["exit_code"],
                "overload_events": s["safety"]["overload_events"],
                "load_avg_1m": round(os.getloadavg()[0], 2),
            }
        )
    ref_kind = "cyclictest" if cmd is not None and all(r["cyclictest"] for r in runs) else "python_sleep_loop"

    def ratio(r: dict[str, Any]) -> float:
        ref = r[ref_kind]
        lat = r["executor_lateness_us"]
        return lat["p99"] / ref["p99_us"] if ref and lat and ref["p99_us"] > 0 else math.nan

    return {
        "duration_s": duration_s,
        "servo_rate_hz": cfg["servo"]["rate_hz"],
        "startup_budget_chain_us": {"p50": round(chain.p50_us, 1), "p95": round(chain.p95_us, 1)},
        # the real-time sensor-to-torque latency against the budget's in-process chain median
        "ratio_s2t_vs_chain_median": {
            q: _spread([r["sensor_to_torque_us"][q] / chain.p50_us for r in runs if r["sensor_to_torque_us"]])
            for q in ("p50", "p99")
        },
        "reference": ref_kind,
        "cyclictest_available": cmd is not None,
        "cyclictest_command": " ".join(cmd) if cmd else None,
        "cyclictest_alone": alone,
        "ratio_lateness_p99_vs_cyclictest_alone": _spread(
            [r["executor_lateness_us"]["p99"] / alone["p99_us"] for r in runs if alone and alone["p99_us"] > 0]
        ),
        "runs": runs,
        "ratio_lateness_p99": _spread([ratio(r) for r in runs]),
        "executor_lateness_p99_us": _spread([r["executor_lateness_us"]["p99"] for r in runs]),
        "reference_p99_us": _spread([(r[ref_kind] or {}).get("p99_us", math.nan) for r in runs]),
        "python_loop_p99_us": _spread([(r["python_sleep_loop"] or {}).get("p99_us", math.nan) for r in runs]),
        "executor_miss_rate": _spread([r["executor_miss_rate"] for r in runs]),
        "executor_max_consecutive_misses": _spread([r["executor_max_consecutive_misses"] for r in runs]),
        "sensor_to_torque_p50_us": _spread([r["sensor_to_torque_us"]["p50"] for r in runs]),
        "sensor_to_torque_p99_us": _spread([r["sensor_to_torque_us"]["p99"] for r in runs]),
        "servo_compute_p50_us": {
            n: _spread([r["nodes"][n]["compute_p50_us"] for r in runs if n in r["nodes"]]) for n in SERVO_CHAIN
        },
    }
