"""What the Rerun viewer costs the servo loop: real-time runs with the viewer on and off, side by side.

    .venv/bin/python scripts/bench_viewer.py [configs/puma.yaml] [--duration 10] [--repeats 2] [--json out.json]

The viewer section of ``nasrem bench`` on its own (:func:`nasrem.bench.bench_viewer`): ``repeats``
off/on pairs in alternating order, per servo-chain node the wake-up lateness p99, compute p99 and
misses, the sensor-to-torque p99, and the viewer's own cycle cost. Read the ratios and the spread
between repeats, not the absolute numbers: the machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nasrem.bench import bench_viewer, format_viewer, machine_description  # noqa: E402
from nasrem.config import load_config  # noqa: E402
from nasrem.errors import NasremError  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Command line: the config, then the run length and the number of off/on pairs."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", default=str(ROOT / "configs" / "puma.yaml"))
    p.add_argument("--duration", type=float, default=10.0, help="length of each run [s]")
    p.add_argument("--repeats", type=int, default=2, help="off/on pairs")
    p.add_argument("--json", type=Path, help="write every run's numbers here")
    args = p.parse_args(argv)
    try:
        report = bench_viewer(load_config(args.config), args.duration, args.repeats)
    except NasremError as exc:
        print(f"bench_viewer: {exc}", file=sys.stderr)
        return 1
    m = machine_description()
    print(f"machine: {m.get('cpu')}, {m.get('cores')} cores, Linux {m.get('kernel')}, Python {m.get('python')}")
    print("\n".join(format_viewer(report)))
    if args.json:
        args.json.write_text(json.dumps({"machine": m, "config": args.config, **report}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
