"""Press on a surface and slide along it, on a live hybrid_force run (``nasrem run
configs/puma_force_idle.yaml``).

Down along the world's z to ``--clearance`` above where the plan ends, a force segment (approach until
contact, press at ``--force`` newtons, slide ``--slide`` metres along x, release, retract), and back
up to the start. The run checks each command before it accepts it (reachability, joint limits,
collision; the segment's force against the run's limit) and reports its status.

    python examples/press_and_slide.py [RUN_ID | zenoh:tcp/HOST:7447] [--down 0.04] [--force 15] [--slide 0.05]

Exit code 0 when every step is done, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import nasrem
from nasrem.errors import NasremError


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("target", nargs="?", help="run id, or zenoh:<endpoint> (default: the only live run)")
    p.add_argument("--down", type=float, default=0.04, help="how far down before the segment [m]")
    p.add_argument("--force", type=float, default=15.0, help="the press force [N]")
    p.add_argument("--slide", type=float, default=0.05, help="the slide along the world's x [m]")
    p.add_argument("--travel", type=float, default=0.06, help="the approach's travel before no_contact [m]")
    args = p.parse_args()
    with nasrem.connect(args.target, name="press_and_slide") as arm:
        start = np.array(arm.read("td.progress")["plan_end_T"], dtype=float).reshape(4, 4)
        above = start.copy()
        above[2, 3] -= args.down
        steps = [
            ("down", lambda: arm.move_pose(above, duration=1.5)),
            (
                "press and slide",
                lambda: arm.force_segment(
                    set_point_n=args.force, slide_m=[args.slide, 0.0, 0.0], approach_max_travel_m=args.travel
                ),
            ),
            ("up", lambda: arm.move_pose(start, duration=1.5)),
        ]
        ok = True
        for what, send in steps:
            t0 = time.monotonic()
            cmd = send()
            status = cmd.wait(timeout=120)
            tool = np.array(arm.read("wm.kinematics")["T"], dtype=float).reshape(4, 4)[:3, 3]
            said = f" ({cmd.message})" if status != "done" else ""
            print(f"{what:16s} {status:10s} {time.monotonic() - t0:5.2f} s  tool at {np.round(tool, 4).tolist()}{said}")
            ok = ok and status == "done"
            if not ok:
                break
    return 0 if ok else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except NasremError as exc:  # no live run, several, a run that ended: what to do, not a traceback
        print(f"press_and_slide.py: {exc}", file=sys.stderr)
        sys.exit(2)
