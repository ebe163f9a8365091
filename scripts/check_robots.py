"""The serial arms of example-robot-data through the self-test and configs/any_robot.yaml (make check-robots).

Each arm: its URDF from the package (``cmeel.prefix/share/example-robot-data/robots``, ``package://``
resolved there through NASREM_PACKAGE_PATH), the chain to its tip link (the Panda's fingers locked),
``nasrem robot check``'s checks, then configs/any_robot.yaml in lockstep under computed torque. Prints a
table; exits 1 when an arm fails a check or misses the any-robot bounds (joint RMS <= 2 mrad, no
torque-limit violation).
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: name, URDF below the package's robots/ folder, tip link
ARMS = [
    ("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0"),
    ("panda", "panda_description/urdf/panda.urdf", "panda_hand"),
]
RMS_BOUND_RAD = 2e-3


def share_dir() -> Path:
    try:
        dist = distribution("example-robot-data")
    except PackageNotFoundError:
        sys.exit("example-robot-data is not installed: run make check-robots (it installs it in .venv-robots)")
    return Path(str(dist.locate_file("cmeel.prefix/share")))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="check_robots.py", description=__doc__.split("\n\n")[0] if __doc__ else "")
    parser.parse_args(argv)
    share = share_dir()
    os.environ["NASREM_PACKAGE_PATH"] = str(share)
    from nasrem.config import load_config
    from nasrem.description.robot_description import RobotDescription
    from nasrem.run import run
    from nasrem.run.robot_check import run_checks

    robots = share / "example-robot-data" / "robots"
    rows, failed = [], False
    for name, urdf, tip in ARMS:
        desc = RobotDescription.load({"file": str(robots / urdf), "tip_link": tip})
        bad = [f"{c.name}: {c.detail}" for c in run_checks(desc) if not c.ok]
        overrides = [f"robot.file={robots / urdf}", f"robot.tip_link={tip}"]
        cfg = load_config(ROOT / "configs" / "any_robot.yaml", overrides)
        cfg["clock"] = "lockstep"
        s = run(cfg, _plan_s(cfg), quiet=True)
        tr, sf = s["tracking"], s["safety"]
        ok = not bad and s["exit_code"] == 0 and tr["rms_joint_error_rad"] <= RMS_BOUND_RAD
        ok = ok and sf["torque_limit_violations"] == 0
        failed |= not ok
        rows.append((name, desc.dof, "ok" if not bad else "; ".join(bad), tr["rms_joint_error_rad"],
                     tr["max_joint_error_rad"], sf["saturation_cycles"], sf["torque_limit_violations"],
                     "ok" if ok else "FAILED"))  # fmt: skip
    head = f"{'arm':8s} {'dof':>3s} {'rms mrad':>9s} {'max mrad':>9s} {'saturated':>9s} {'violations':>10s}"
    print(head + "  self-test / verdict")
    for name, dof, check, rms, mx, sat, vio, verdict in rows:
        print(f"{name:8s} {dof:3d} {1e3 * rms:9.3f} {1e3 * mx:9.3f} {sat:9d} {vio:10d}  {check} / {verdict}")
    return 1 if failed else 0


def _plan_s(cfg: dict[str, Any]) -> float:
    from nasrem.config.sections import run_sections
    from nasrem.td.planner import make_trajectory

    return make_trajectory(run_sections(cfg).td.trajectory).duration_s


if __name__ == "__main__":
    sys.exit(main())
