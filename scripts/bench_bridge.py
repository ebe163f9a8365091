"""The Level-2 command interface and the Zenoh bridge, measured side by side in real-time runs.

    .venv/bin/python scripts/bench_bridge.py [--duration 20] [--repeats 3] [--commands 12] [--json out.json]

Command-to-motion latency locally and over Zenoh on loopback (p50, p99), the state rate a remote
subscriber sustains, the bridge's CPU share, and the chain's sensor-to-torque p99 and executor misses
with the bridge on against off in alternating pairs (:mod:`nasrem.bench.bridge`). Prints the host's
interpreter speed beside the figures: read the ratios and spreads, not the absolute numbers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nasrem.bench import machine_description  # noqa: E402
from nasrem.bench.bridge import bench_bridge, check_duration, format_bridge  # noqa: E402
from nasrem.bench.realtime import cyclictest_command, parse_cyclictest  # noqa: E402
from nasrem.config import load_config  # noqa: E402
from nasrem.errors import NasremError  # noqa: E402


def python_loop_ns(n: int = 2_000_000) -> float:
    """The interpreter's speed now: ns per iteration of a bare ``x += 1`` loop."""
    t0 = time.perf_counter_ns()
    x = 0
    for _ in range(n):
        x += 1  # noqa: SIM113 (the loop measured)
    return (time.perf_counter_ns() - t0) / n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=20.0, help="length of each run [s]")
    p.add_argument("--repeats", type=int, default=3, help="off/on pairs")
    p.add_argument("--commands", type=int, default=12, help="commands per run")
    p.add_argument("--json", type=Path, help="write every run's numbers here")
    args = p.parse_args(argv)
    try:
        check_duration(args.duration, args.commands)
    except NasremError as exc:
        print(f"bench_bridge: {exc}", file=sys.stderr)
        return 2
    m = machine_description()
    print(f"machine: {m.get('cpu')}, {m.get('cores')} cores, Linux {m.get('kernel')}, Python {m.get('python')}")
    m["python_loop_ns"] = python_loop_ns()
    cmd = cyclictest_command(10000, 1000, 80)
    if cmd is not None:
        m["cyclictest_us"] = parse_cyclictest(subprocess.run(cmd, capture_output=True, text=True).stdout)
    print(
        f"  a bare x += 1 loop: {m['python_loop_ns']:.0f} ns per iteration; cyclictest 10 s: {m.get('cyclictest_us')}"
    )
    try:
        report = bench_bridge(
            load_config(ROOT / "configs" / "puma_idle.yaml"), args.duration, args.repeats, args.commands
        )
    except NasremError as exc:
        print(f"bench_bridge: {exc}", file=sys.stderr)
        return 1
    print("\n".join(format_bridge(report)))
    if args.json:
        args.json.write_text(json.dumps({"machine": m, **report}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
