"""Log a live run's joint state to CSV: tick, θ [rad | m], θ̇ [/s] from SP's ``sp.joint_state``.

python examples/state_logger.py [RUN_ID | zenoh:tcp/HOST:7447] [--rate 100] [--samples 500] [--out state.csv]
"""

from __future__ import annotations

import argparse
import csv
import sys

import nasrem
from nasrem.errors import NasremError


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("target", nargs="?", help="run id, or zenoh:<endpoint> (default: the only live run)")
    p.add_argument("--rate", type=float, default=100.0, help="samples per second at most [Hz]")
    p.add_argument("--samples", type=int, default=500, help="how many samples to log")
    p.add_argument("--out", default="-", help="CSV file (default: standard output)")
    args = p.parse_args()
    out = sys.stdout if args.out == "-" else open(args.out, "w", newline="")  # noqa: SIM115
    try:
        with nasrem.connect(args.target, name="state_logger") as arm:
            w = csv.writer(out)
            w.writerow(["tick", *(f"q{i + 1}" for i in range(arm.dof)), *(f"qd{i + 1}" for i in range(arm.dof))])
            last, written = None, 0
            for rec in arm.subscribe("sp.joint_state", rate_hz=args.rate):
                if written >= args.samples:
                    break
                tick = int(rec["src_tick"])
                if tick == last:
                    continue
                last, written = tick, written + 1
                w.writerow([tick, *(f"{x:.6f}" for x in rec["q"]), *(f"{x:.6f}" for x in rec["qd"])])
    finally:
        if out is not sys.stdout:
            out.close()
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except NasremError as exc:  # no live run, several, a run that ended: what to do, not a traceback
        print(f"state_logger.py: {exc}", file=sys.stderr)
        sys.exit(2)
