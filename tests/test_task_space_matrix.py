"""The task-space contract's whole matrix (issue #17 item 3, #16 item 6): every combination of
Op_algorithm x C_o x C_z x servo algorithm x plan space is either refused before any process starts,
naming its keys, or runs 1 s (simulated) through the in-process node set with no saturated demand and
a tracking error within the bound: joint RMS <= 1e-3 rad for a joint plan, tool RMS <= 1 mm for a
Cartesian one (the error between the executor's set point, after job assignment, and the arm).

The arm is the PUMA 560 on its shipped configs (puma.yaml's joint plan, puma_cartesian.yaml's Cartesian
plan), with the operator's scripted master. C_o takes C_z's frames (T_w, T_ee) so that only the kinds
differ; a C_o whose frames differ is refused elsewhere (tests/test_config.py).
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nasrem.config.sections import run_sections
from nasrem.config.validation import load_config
from nasrem.description.robot_description import pose_from_xyz_rpy, xyz_rpy_from_pose
from nasrem.errors import ConfigError
from nasrem.initial import with_start_configuration
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import ALGORITHM_IDS, Mode
from nasrem.td.torque_gains import check_static_error
from nasrem.wm.robot import Robot

OP_ALGORITHMS = ("autonomous", "teleoperation", "shared")
KINDS = ("joint", "end_effector", "world")
PLANS = {"joint": "configs/puma.yaml", "cartesian": "configs/puma_cartesian.yaml"}
SECONDS = 1.0
JOINT_RMS_RAD = 1e-3
TOOL_RMS_M = 1e-3
#: The keys of a combination: a refusal names one of them.
COMBINATION_KEYS = {"operator.algorithm", "operator.C_o", "operator.C_o.kind", "td.C_z", "td.C_z.kind"} | {
    "td.servo_algorithm",
    "td.trajectory.space",
}

COMBINATIONS = list(itertools.product(OP_ALGORITHMS, KINDS, KINDS, tuple(ALGORITHM_IDS), tuple(PLANS)))


def _overrides(op: str, c_o: str, c_z: str, law: str, plan: str) -> list[str]:
    base = load_config(PLANS[plan])
    cz = base["td"]["C_z"]
    frames = [f"td.C_z.{k}={_pose(cz[k])}" for k in ("T_w", "T_ee") if cz[k] is not None]
    same = [f"operator.C_o.{k}={_pose(cz[k])}" for k in ("T_w", "T_ee") if cz[k] is not None]
    return [
        f"operator.algorithm={op}",
        f"operator.C_o.kind={c_o}",
        f"td.C_z.kind={c_z}",
        f"td.servo_algorithm={law}",
        *frames,
        *same,
        *(_in_the_start_tool_frame(base) if c_z == "end_effector" and plan == "cartesian" else []),
    ]


def _in_the_start_tool_frame(base: dict[str, Any]) -> list[str]:
    """The Cartesian plan as C_z = end_effector takes it: each waypoint relative to the first, from the
    arm standing at the first (the same path as the world plan's)."""
    start_q = with_start_configuration(base)["start_q"]
    poses = [pose_from_xyz_rpy(np.array(w[:3]), np.array(w[3:])) for w in base["td"]["trajectory"]["waypoints"]]
    relative = [xyz_rpy_from_pose(np.linalg.inv(poses[0]) @ T) for T in poses]
    waypoints = [[*xyz, *rpy] for xyz, rpy in relative]
    return [f"plant.initial_q={list(start_q)}", f"td.trajectory.waypoints={waypoints}"]


def _pose(p: dict[str, Any]) -> str:
    return f"{{xyz: {list(p['xyz'])}, rpy: {list(p['rpy'])}}}"


def outcome(op: str, c_o: str, c_z: str, law: str, plan: str) -> dict[str, Any]:
    """Refused (with the key) or run: saturated cycles, the RMS tracking error, whether it held."""
    try:
        cfg = with_start_configuration(load_config(PLANS[plan], _overrides(op, c_o, c_z, law, plan)))
        robot = Robot.load(cfg["robot"])
        sections = run_sections(cfg)
        check_static_error(
            robot, sections.td, sections.goals, np.asarray(cfg["start_q"], dtype=float)
        )  # (as nasrem run does)
    except ConfigError as exc:
        return {"refused": exc.key, "why": str(exc)}
    cfg["clock"] = "lockstep"
    ticks = int(SECONDS * cfg["servo"]["rate_hz"])
    with InProcessNodeSet(cfg, "lockstep") as ns:
        sv = ns.gds.ring_reader("hist.servo", start="oldest")
        for k in range(ticks):
            ns.step(k)
        s = sv.new_buffer(ticks + 8)
        s = s[: sv.read_new(s)[0]]
    limits = robot.torque_limits
    joint = plan == "joint"
    err = (s["q_d"] - s["q"]) if joint else (s["x_d"] - s["x"])
    rms = float(np.sqrt(np.mean(np.max(np.abs(err), axis=1) ** 2) if joint else np.mean(np.sum(err**2, axis=1))))
    return {
        "refused": None,
        "saturated": int((np.abs(s["tau_demand"]) > limits).any(axis=1).sum()),
        "rms": rms,
        "held": int((s["mode"] != Mode.RUNNING).sum()),
    }


@pytest.mark.slow
@pytest.mark.parametrize("combo", COMBINATIONS, ids=["-".join(c) for c in COMBINATIONS])
def test_each_combination_is_refused_naming_its_keys_or_tracks_within_the_bound(combo: tuple[str, ...]) -> None:
    got = outcome(*combo)
    if got["refused"] is not None:
        assert got["refused"] in COMBINATION_KEYS, got
        return
    bound = JOINT_RMS_RAD if combo[4] == "joint" else TOOL_RMS_M
    assert got["saturated"] == 0 and got["held"] == 0 and got["rms"] <= bound, got


def test_the_matrix_accepts_each_operation_and_plan_space_somewhere() -> None:
    """The contract maps, not only refuses: every (Op_algorithm, plan space) has accepted combinations
    (checked by validation alone: the runs are the test above's)."""
    accepted = set()
    for combo in COMBINATIONS:
        try:
            load_config(PLANS[combo[4]], _overrides(*combo))
        except ConfigError:
            continue
        accepted.add((combo[0], combo[4]))
    assert accepted == set(itertools.product(OP_ALGORITHMS, PLANS))


#: One accepted combination of each (Op_algorithm, plan space), run as the multi-process node set.
MULTIPROCESS = [
    ("autonomous", "joint", "joint", "computed_torque", "joint"),
    ("autonomous", "world", "world", "operational_space", "cartesian"),
    ("teleoperation", "joint", "joint", "feedforward", "joint"),
    ("teleoperation", "world", "world", "resolved_rate", "cartesian"),
    ("shared", "joint", "world", "computed_torque", "joint"),
    ("shared", "world", "world", "hybrid_force", "cartesian"),
]


@pytest.mark.slow
@pytest.mark.parametrize("combo", MULTIPROCESS, ids=["-".join(c) for c in MULTIPROCESS])
def test_one_combination_of_each_runs_as_the_multi_process_lockstep_node_set(
    combo: tuple[str, ...], tmp_path: Path
) -> None:
    summary = tmp_path / "s.json"
    sets = [a for o in _overrides(*combo) for a in ("--set", o)]
    proc = _nasrem(["run", PLANS[combo[4]], *sets, "--lockstep", "--duration", str(SECONDS), "--summary", str(summary)])
    assert proc.returncode == 0, proc.stderr
    s = json.loads(summary.read_text())
    t = s["tracking"]
    rms = t["rms_joint_error_rad"] if combo[4] == "joint" else t["rms_cartesian_error_m"]
    bound = JOINT_RMS_RAD if combo[4] == "joint" else TOOL_RMS_M
    assert s["safety"]["saturation_cycles"] == 0 and rms <= bound, (rms, s["safety"])


def test_a_refused_combination_exits_2_before_any_process_starts_naming_its_keys() -> None:
    combo = ("autonomous", "joint", "joint", "pd_gravity", "joint")
    sets = [a for o in _overrides(*combo) for a in ("--set", o)]
    proc = _nasrem(["run", PLANS["joint"], *sets, "--lockstep", "--duration", "0.2"])
    assert proc.returncode == 2, proc.stderr
    assert "td.servo_algorithm" in proc.stderr and "td.gains.pd_kp" in proc.stderr and "Traceback" not in proc.stderr


def _nasrem(args: list[str]) -> subprocess.CompletedProcess[str]:
    extra = ["--rerun", "off", "--quiet"]
    return subprocess.run([sys.executable, "-m", "nasrem", *args, *extra], capture_output=True, text=True, timeout=300)


if __name__ == "__main__":  # the matrix's figures, a line each
    for combo in COMBINATIONS:
        if len(sys.argv) > 1 and sys.argv[1] not in " ".join(combo):
            continue
        print(" ".join(combo), outcome(*combo), flush=True)
