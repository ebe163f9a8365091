#!/usr/bin/env python
"""Print the per-call cost of the world-model terms (FK, Jacobian, inverses, RNEA, CRBA, Coriolis, gravity,
Λ, τ_model) for the PUMA 560 and the Panda, each next to the bare Pinocchio/numpy call it wraps.

    .venv/bin/python scripts/bench_wm.py [--robots puma560 panda] [--rounds 200] [--inner 50] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys

from nasrem.errors import NasremError
from nasrem.wm.bench import format_report, measure_world_model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=["puma560", "panda"], help="shipped robot names or paths")
    parser.add_argument("--rounds", type=int, default=200, help="timing rounds (the median is reported)")
    parser.add_argument("--inner", type=int, default=50, help="calls per round")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    try:
        results = measure_world_model(args.robots, rounds=args.rounds, inner=args.inner)
    except (NasremError, ValueError) as exc:
        print(f"bench_wm: {exc}", file=sys.stderr)
        return 2
    print(format_report(results))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
