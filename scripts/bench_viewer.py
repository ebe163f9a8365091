"""What the Rerun viewer costs the servo loop: lateness and misses with the viewer on and off, side by side.

    .venv/bin/python scripts/bench_viewer.py configs/puma.yaml --duration 10 --repeats 2

Runs the node set in real time ``2 × repeats`` times in one session, alternating viewer off / on (so
slow drifts of a shared machine hit both alike), and prints per servo-chain node the wake-up lateness
p99, the compute p99 and the deadline misses, the sensor-to-torque latency, and the ratios on/off.
Timings on shared machines are noisy: read the ratios, and the spread between repeats, not the
absolute numbers. With ``--json PATH`` it also writes every run's numbers.

It uses ``nasrem.run.run(cfg, duration_s, quiet=True, rerun=mode)``; until ``run`` takes ``rerun``
the script adds the viewer node itself, exactly as ``run`` will (first in the start order).
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nasrem.config import load_config  # noqa: E402
from nasrem.errors import NasremError  # noqa: E402
from nasrem.viewer import RerunMode, parse_rerun_option  # noqa: E402

CHAIN = ("arm", "sp", "kinematics", "executor")


def machine() -> str:
    """CPU model, core count and kernel, for the printout."""
    model = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{model}, {os.cpu_count()} CPUs, {platform.system()} {platform.release()}, Python {platform.python_version()}"
    )


def run_once(cfg: dict[str, Any], duration_s: float, mode: RerunMode) -> dict[str, Any]:
    """One real-time run; the viewer is added when ``mode`` is enabled."""
    import nasrem.run as run_module
    from nasrem.nodeset import build_node_specs, servo_period_ns
    from nasrem.viewer.viewer_node import viewer_node_spec

    if "rerun" in inspect.signature(run_module.run).parameters:
        return run_module.run(cfg, duration_s, quiet=True, rerun=mode)
    original = run_module.build_node_specs
    if mode.enabled:
        run_module.build_node_specs = lambda c: [viewer_node_spec(c, mode, servo_period_ns(c)), *build_node_specs(c)]
    try:
        return run_module.run(cfg, duration_s, quiet=True)
    finally:
        run_module.build_node_specs = original


def extract(summary: dict[str, Any]) -> dict[str, Any]:
    """The numbers compared: per chain node lateness/compute p99 [µs] and misses; latency p99 [µs]."""
    nodes = summary["nodes"]
    out: dict[str, Any] = {
        "servo_cycles": summary["servo_cycles"],
        "exit_code": summary["exit_code"],
        "latency_p99_us": (summary["latency_us"]["sensor_to_torque"] or {}).get("p99"),
    }
    for n in CHAIN:
        if n in nodes:
            out[n] = {
                "lateness_p99_us": nodes[n]["lateness_us"]["p99"],
                "compute_p99_us": nodes[n]["compute_us"]["p99"],
                "misses": nodes[n]["misses"],
                "cycles": nodes[n]["cycles"],
            }
    if "viewer" in nodes:
        v = nodes["viewer"]
        out["viewer_node"] = {
            "cycles": v["cycles"],
            "compute_p50_us": v["compute_us"]["p50"],
            "compute_p99_us": v["compute_us"]["p99"],
        }
    return out


def _median(xs: list[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return statistics.median(vals) if vals else None


def _fmt(x: float | None, digits: int = 0) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", default=str(ROOT / "configs" / "puma.yaml"))
    p.add_argument("--duration", type=float, default=10.0, help="length of each run [s]")
    p.add_argument("--repeats", type=int, default=2, help="off/on pairs")
    p.add_argument("--rerun", default=None, help="viewer mode of the 'on' runs (default: save to a temp file)")
    p.add_argument("--json", type=Path, help="write all runs' numbers here")
    args = p.parse_args(argv)
    try:
        cfg = load_config(args.config)
        cfg["clock"] = "realtime"
        tmp = tempfile.mkdtemp(prefix="nasrem_bench_viewer_")
        on_mode = parse_rerun_option(args.rerun or f"save:{tmp}/")
        if not on_mode.enabled:
            raise NasremError("--rerun off: the 'on' runs need a viewer")
        runs: list[dict[str, Any]] = []
        for r in range(args.repeats):
            order = [("off", RerunMode("off")), ("on", on_mode)]
            if r % 2:
                order.reverse()
            for label, mode in order:
                print(f"run {len(runs) + 1}/{2 * args.repeats}: viewer {label} ...", file=sys.stderr, flush=True)
                s = run_once(cfg, args.duration, mode)
                if s["exit_code"]:
                    raise NasremError(f"run with the viewer {label} failed: {s['stop_reason']}")
                runs.append({**extract(s), "viewer": label})
    except NasremError as exc:
        print(f"bench_viewer: {exc}", file=sys.stderr)
        return 1
    off = [x for x in runs if x["viewer"] == "off"]
    on = [x for x in runs if x["viewer"] == "on"]
    print(f"\nmachine: {machine()}")
    print(f"config {args.config}, real time, {args.duration:g} s per run, {args.repeats} off/on pairs (median shown)")
    print(f"{'node':12s} {'lateness p99 us':>22s} {'compute p99 us':>22s} {'misses':>16s}")
    print(
        f"{'':12s} {'off':>7s} {'on':>7s} {'on/off':>6s} {'off':>7s} {'on':>7s} {'on/off':>6s} {'off':>7s} {'on':>7s}"
    )
    for n in CHAIN:
        if n not in runs[0]:
            continue
        lo = _median([x[n]["lateness_p99_us"] for x in off])
        ln = _median([x[n]["lateness_p99_us"] for x in on])
        co = _median([x[n]["compute_p99_us"] for x in off])
        cn = _median([x[n]["compute_p99_us"] for x in on])
        mo = _median([x[n]["misses"] for x in off])
        mn = _median([x[n]["misses"] for x in on])
        rl = _fmt(ln / lo, 2) if lo and ln is not None else "-"
        rc = _fmt(cn / co, 2) if co and cn is not None else "-"
        print(f"{n:12s} {_fmt(lo):>7s} {_fmt(ln):>7s} {rl:>6s} {_fmt(co):>7s} {_fmt(cn):>7s} {rc:>6s} "
              f"{_fmt(mo):>7s} {_fmt(mn):>7s}")  # fmt: skip
    lo, ln = _median([x["latency_p99_us"] for x in off]), _median([x["latency_p99_us"] for x in on])
    ratio = _fmt(ln / lo, 2) if lo and ln is not None else "-"
    print(f"{'sensor→τ':12s} {_fmt(lo):>7s} {_fmt(ln):>7s} {ratio:>6s}   (latency p99 us)")
    views = [x["viewer_node"] for x in on if "viewer_node" in x]
    if views:
        c50 = _median([v["compute_p50_us"] for v in views])
        c99 = _median([v["compute_p99_us"] for v in views])
        cycles = _median([v["cycles"] for v in views])
        print(f"viewer itself: {_fmt(cycles)} cycles, compute p50 {_fmt(c50)} us, p99 {_fmt(c99)} us")
    for x in runs:
        per = ", ".join(f"{n} {x[n]['lateness_p99_us']:.0f}/{x[n]['misses']}" for n in CHAIN if n in x)
        print(f"  viewer {x['viewer']:3s}: {x['servo_cycles']} servo cycles; lateness p99 us/misses: {per}")
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "config": args.config, "runs": runs}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
