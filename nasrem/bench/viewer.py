"""Real-time runs with the viewer on and off, alternating: what the viewer costs the servo chain."""

from __future__ import annotations

import copy
import statistics
import tempfile
from typing import Any

from nasrem.bench.goals import SERVO_CHAIN
from nasrem.bench.machine import _f
from nasrem.errors import NasremError


# -- the viewer ------------------------------------------------------------------------------------
def _viewer_run_figures(s: dict[str, Any]) -> dict[str, Any]:
    """What one real-time run says about the viewer's cost: per servo-chain node (and the arm) the
    wake-up lateness p99 [µs], compute p99 [µs] and misses; the sensor-to-torque p99; the viewer's own work."""
    nodes = s["nodes"]
    out: dict[str, Any] = {
        "executor_lateness_p99_us": nodes["executor"]["lateness_us"]["p99"],
        "executor_miss_rate": nodes["executor"]["miss_rate"],
        "executor_cycles": nodes["executor"]["cycles"],
        "sensor_to_torque_p99_us": (s["latency_us"]["sensor_to_torque"] or {}).get("p99"),
        "chain": {
            n: {
                "lateness_p99_us": nodes[n]["lateness_us"]["p99"],
                "compute_p99_us": nodes[n]["compute_us"]["p99"],
                "misses": nodes[n]["misses"],
            }
            for n in ("arm", *SERVO_CHAIN)
            if n in nodes
        },
    }
    if "viewer" in nodes:
        v = nodes["viewer"]
        out["viewer_node"] = {
            "cycles": v["cycles"],
            "compute_p50_us": v["compute_us"]["p50"],
            "compute_p99_us": v["compute_us"]["p99"],
        }
    return out


def bench_viewer(cfg: dict[str, Any], duration_s: float, repeats: int) -> dict[str, Any]:
    """Real-time runs with the viewer saving to a temporary file and without it, ``repeats`` off/on
    pairs in alternating order (off-on, on-off, ...) so a slow drift of a shared machine hits both."""
    from nasrem.run import run
    from nasrem.viewer.rerun_mode import parse_rerun_option

    if duration_s <= 0:
        return {"measured": False, "note": "no run length given"}
    runs: dict[str, list[dict[str, Any]]] = {"off": [], "on": []}
    with tempfile.TemporaryDirectory(prefix="nasrem-bench-") as tmp:
        for r in range(repeats):
            order = ("off", "on") if r % 2 == 0 else ("on", "off")
            for mode_name in order:
                c = copy.deepcopy(cfg)
                c["clock"] = "realtime"
                # Side by side on whatever the host is now: a budget refusing a busy hour gives no pair.
                c["servo"]["startup_budget"] = False
                mode = parse_rerun_option("off" if mode_name == "off" else f"save:{tmp}/")
                s = run(c, duration_s, quiet=True, rerun=mode)
                if s["exit_code"]:
                    raise NasremError(f"viewer {mode_name} run failed: {s.get('stop_reason')}")
                runs[mode_name].append(_viewer_run_figures(s))

    def med(mode: str, key: str) -> float:
        return statistics.median([r[key] for r in runs[mode] if r[key] is not None])

    def med_chain(mode: str, node: str, key: str) -> float:
        return statistics.median([r["chain"][node][key] for r in runs[mode]])

    keys = ("executor_lateness_p99_us", "executor_miss_rate", "sensor_to_torque_p99_us")
    views = [r["viewer_node"] for r in runs["on"] if "viewer_node" in r]
    pairs = list(zip(runs["off"], runs["on"], strict=True))
    return {
        "measured": True,
        "duration_s": duration_s,
        "pairs": len(pairs),
        # Each pair's on/off ratio, then their median: a drift of the host between pairs cancels.
        "on_vs_off_s2t_p99": _median_ratio(pairs, "sensor_to_torque_p99_us"),
        "on_vs_off_miss_rate": _median_ratio(pairs, "executor_miss_rate", floor=_one_miss),
        "runs": runs,
        **{k: {"off": med("off", k), "on": med("on", k)} for k in keys},
        "chain": {
            n: {k: {"off": med_chain("off", n, k), "on": med_chain("on", n, k)} for k in runs["off"][0]["chain"][n]}
            for n in runs["off"][0]["chain"]
        },
        "viewer_compute_p50_us": statistics.median([v["compute_p50_us"] for v in views]) if views else None,
    }


def _one_miss(run: dict[str, Any]) -> float:
    """The miss rate of one miss in the run: a rate below it counts as that (0 misses against 0 is 1.0)."""
    return 1.0 / max(1, int(run["executor_cycles"]))


def _median_ratio(pairs: list[tuple[dict[str, Any], dict[str, Any]]], key: str, floor: Any = None) -> float | None:
    """The median over (off, on) pairs of ``on[key] / off[key]`` (values floored by ``floor(run)``)."""
    ratios = []
    for off, on in pairs:
        a, b = off[key], on[key]
        if a is None or b is None:
            continue
        if floor is not None:
            a, b = max(a, floor(off)), max(b, floor(on))
        if a > 0:
            ratios.append(b / a)
    return round(statistics.median(ratios), 3) if ratios else None


def format_viewer(v: dict[str, Any]) -> list[str]:
    """The viewer on/off comparison of :func:`bench_viewer` as text lines."""
    if not v.get("measured"):
        return [f"viewer cost: not measured ({v.get('note')})"]
    lines = [
        f"viewer off -> on ({v['duration_s']} s runs, {len(v['runs']['on'])} pairs, medians): executor "
        f"lateness p99 {v['executor_lateness_p99_us']['off']:.0f} -> {v['executor_lateness_p99_us']['on']:.0f} "
        f"us, misses {100 * v['executor_miss_rate']['off']:.2f} -> {100 * v['executor_miss_rate']['on']:.2f} %, "
        f"sensor-to-torque p99 {_f(v['sensor_to_torque_p99_us']['off'], '.0f')} -> "
        f"{_f(v['sensor_to_torque_p99_us']['on'], '.0f')} us; the viewer's cycle p50 "
        f"{_f(v['viewer_compute_p50_us'], '.0f')} us",
        f"  on / off, median of the {v['pairs']} pairs' ratios: sensor-to-torque p99 {_f(v['on_vs_off_s2t_p99'])}, "
        f"executor miss rate {_f(v['on_vs_off_miss_rate'])}",
    ]
    for n, c in v["chain"].items():
        lines.append(
            f"  {n:<11} lateness p99 {c['lateness_p99_us']['off']:6.0f} -> {c['lateness_p99_us']['on']:6.0f} us"
            f"  compute p99 {c['compute_p99_us']['off']:6.0f} -> {c['compute_p99_us']['on']:6.0f} us"
            f"  misses {c['misses']['off']:5.0f} -> {c['misses']['on']:5.0f}"
        )
    return lines
