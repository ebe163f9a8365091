"""A pick-style sequence of moves on a live run (e.g. ``nasrem run configs/puma_idle.yaml``).

Above the part in joint space, down along the tool's z, a pause, up again, over to the place position,
down, up, and back to the start. Each move is checked by the run before it is accepted (joint,
velocity, acceleration and torque limits, reachability, collision) and reports its status.

    python examples/pick_sequence.py [RUN_ID | zenoh:tcp/HOST:7447] [--depth 0.05]

Exit code 0 when every move is done, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import nasrem
from nasrem.errors import NasremError


def along_tool_z(d: float) -> np.ndarray:
    """A tool-frame displacement of ``d`` [m] along the tool's z (a relative pose for frame="tool")."""
    T = np.eye(4)
    T[2, 3] = d
    return T


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("target", nargs="?", help="run id, or zenoh:<endpoint> (default: the only live run)")
    p.add_argument("--depth", type=float, default=0.05, help="how far down along the tool's z [m]")
    args = p.parse_args()
    with nasrem.connect(args.target, name="pick_sequence") as arm:
        start = arm.state().q
        above_pick = start + np.array([0.3, 0.1, -0.1, 0.0, 0.1, 0.0])[: len(start)]
        above_place = start + np.array([-0.3, 0.1, -0.1, 0.0, 0.1, 0.0])[: len(start)]
        steps = [
            ("above the part", lambda: arm.move_joints(above_pick, duration=1.5)),
            ("down", lambda: arm.move_pose(along_tool_z(args.depth), duration=1.0, frame="tool")),
            ("up", lambda: arm.move_pose(along_tool_z(-args.depth), duration=1.0, frame="tool")),
            ("above the place", lambda: arm.move_joints(above_place, duration=2.0)),
            ("down", lambda: arm.move_pose(along_tool_z(args.depth), duration=1.0, frame="tool")),
            ("up", lambda: arm.move_pose(along_tool_z(-args.depth), duration=1.0, frame="tool")),
            ("home", lambda: arm.move_joints(start, duration=1.5)),
        ]
        ok = True
        for what, send in steps:
            t0 = time.monotonic()
            status = send().wait(timeout=60)
            q = arm.state().q
            print(f"{what:16s} {status:10s} {time.monotonic() - t0:5.2f} s  q = {np.round(q, 3).tolist()}")
            ok = ok and status == "done"
            if not ok:
                break
    return 0 if ok else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except NasremError as exc:  # no live run, several, a run that ended: what to do, not a traceback
        print(f"pick_sequence.py: {exc}", file=sys.stderr)
        sys.exit(2)
