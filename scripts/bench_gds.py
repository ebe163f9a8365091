"""Benchmark the global data system against multiprocessing Pipe and Queue, and the wake-up methods.

    .venv/bin/python scripts/bench_gds.py [--ops 20000] [--handoff 1000] [--json out.json]

The measuring functions live in :mod:`nasrem.gds.bench` and :mod:`nasrem.runtime.bench` (they return
dicts); this script prints them as tables, with the machine they ran on.
"""

from __future__ import annotations

import argparse
import json
import sys

from nasrem.gds.bench import format_table, run_all
from nasrem.runtime.bench import bench_sleep, format_sleep_table


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ops", type=int, default=20_000, help="write/read operations timed")
    parser.add_argument("--handoff", type=int, default=1000, help="hand-off samples per method")
    parser.add_argument("--sleep-cycles", type=int, default=1000, help="cycles per wake-up method")
    parser.add_argument("--json", help="also write the raw report to this file")
    args = parser.parse_args(argv)
    report = run_all(args.ops, args.handoff)
    print(format_table(report))
    print()
    sleep = bench_sleep(args.sleep_cycles)
    print(format_sleep_table(sleep))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"gds": report, "sleep": sleep}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
