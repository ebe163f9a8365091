"""Level-2 commands on a Cartesian plan: tool-pose lines the executor follows in C_z, and force segments
(approach, press, slide, release, retract) under hybrid_force, checked before they are accepted
(nasrem.td.pose_commands, nasrem.l2, nasrem.td.td_node)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_l2_commands import _segments, connect_when_running, idle_config, stepped, stop_run, until

from nasrem.client.local import Arm
from nasrem.config import load_config
from nasrem.interfaces.vocabulary import CommandKind, ForcePhase
from nasrem.td.pose_commands import CartesianCommandPlan
from nasrem.wm.representations import rotz

ROOT = Path(__file__).resolve().parents[1]
FORCE_IDLE = ROOT / "configs" / "puma_force_idle.yaml"
START = [0.58, -0.15, 0.35, np.pi, 0.0, 0.0]


def force_idle(*overrides: str) -> dict:
    cfg = load_config(FORCE_IDLE, list(overrides))
    cfg["clock"] = "lockstep"
    return cfg


def _line_command(T0: np.ndarray, T1: np.ndarray, duration_s: float) -> np.ndarray:
    from nasrem.interfaces.records import record_dtypes

    v = np.zeros((), dtype=record_dtypes(6)["l2.command"])
    v["kind"] = int(CommandKind.MOVE_POSE)
    v["T_start"], v["T_goal"], v["duration_s"] = T0, T1, duration_s
    return v


def test_a_pose_line_is_straight_rest_to_rest_and_its_rates_are_its_derivatives() -> None:
    plan = CartesianCommandPlan([START], [1.0])
    T0 = plan.end.copy()
    T1 = T0.copy()
    T1[:3, 3] += [0.05, -0.02, -0.04]
    T1[:3, :3] = rotz(0.3) @ T0[:3, :3]
    assert plan.take(7, _line_command(T0, T1, 2.0), s_now=0.5)
    assert not plan.take(8, _line_command(T0, T1, 1.0), s_now=0.5)  # starts where the plan no longer ends
    t0, t1 = plan.piece_times(0)
    assert (t0, t1) == (1.0, 3.0)  # after the configured plan's last knot (1 s), 2 s long
    h = 1e-6
    for t in (1.3, 2.0, 2.7):
        plan.sample(t)
        T, twist, accel = plan.T.copy(), plan.twist.copy(), plan.accel.copy()
        # on the straight line, the rotation about the world's z only
        d = T[:3, 3] - T0[:3, 3]
        assert np.linalg.norm(np.cross(d, T1[:3, 3] - T0[:3, 3])) < 1e-12
        plan.sample(t + h)
        T_h, twist_h = plan.T.copy(), plan.twist.copy()
        np.testing.assert_allclose((T_h[:3, 3] - T[:3, 3]) / h, twist[:3], atol=1e-6)
        np.testing.assert_allclose((twist_h - twist) / h, accel, atol=1e-4)
        omega = (T_h[:3, :3] - T[:3, :3]) / h @ T[:3, :3].T  # skew(ω)
        np.testing.assert_allclose([omega[2, 1], omega[0, 2], omega[1, 0]], twist[3:], atol=1e-6)
    plan.sample(3.5)
    np.testing.assert_allclose(plan.T, T1, atol=1e-12)
    assert not plan.twist.any() and plan.goal_error(0, T1) == 0.0
    plan.cut(3.5)
    assert plan.commands == 1 and plan.end_time == 3.5


def test_force_segments_are_refused_where_they_cannot_run_and_joint_goals_on_a_cartesian_plan() -> None:
    with stepped(idle_config()) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running")
        assert arm.force_segment(set_point_n=10.0).status.startswith(
            "rejected: force segments run under td.servo_algorithm hybrid_force on a Cartesian plan"
        )
    cfg = load_config(ROOT / "configs" / "puma_force.yaml")
    cfg["clock"] = "lockstep"
    with stepped(cfg) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running", 60)
        T = arm.read("td.progress")["plan_end_T"].copy()
        assert arm.move_pose(T, duration=1.0).status.startswith("rejected: the force task owns the plan")
    with stepped(force_idle()) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running", 60)
        assert arm.move_joints(arm.state().q + 0.1, duration=1.0).status.startswith(
            "rejected: the run's plan is Cartesian"
        )


def test_a_client_presses_slides_and_retracts_with_a_force_segment() -> None:
    """Down the line, a segment at 15 N with a 5 cm slide measured against MuJoCo's own contact force,
    and back up; what comes before the segment is done, or would break a limit, is rejected."""
    with stepped(force_idle()) as ns, Arm(ns.gds.name, name="presser") as arm:
        assert until(lambda: arm.state().mode == "running", 60)
        start = arm.read("td.progress")["plan_end_T"].copy()
        above = start.copy()
        above[2, 3] -= 0.04
        down = arm.move_pose(above, duration=1.5)
        assert down.status == "accepted", down.message
        for bad, why in (
            ({"set_point_n": 100.0}, "td.force.set_point_n: expected contact_n < set_point_n < limit_n"),
            ({"limit_n": 100.0}, "td.force.limit_n: the run's safety limit"),
            ({"stiffness": 1.0}, "td.force.stiffness: unknown key"),
            ({"slide_m": [2.0, 0.0, 0.0], "slide_s": 60.0}, "the force segment (contact deepest) "),  # past the reach
            (
                {"slide_m": [0.1, 0.0, 0.0], "slide_s": 0.02},
                "the force segment (contact deepest) at 5 % of the way: joint",
            ),
        ):
            got = arm.force_segment(**bad).status
            assert got.startswith(f"rejected: {why}"), got
        seg = arm.force_segment(set_point_n=15.0, slide_m=[0.05, 0.0, 0.0])
        assert seg.status == "accepted", seg.message
        after = arm.move_pose(start, duration=1.5).status
        assert after.startswith(f"rejected: force segment {seg.id} ends where the surface is"), after
        hw = arm.gds.ring_reader("hist.hw", start="now")
        servo = arm.gds.ring_reader("hist.servo", start="now")
        assert down.wait(60) == "done"
        assert seg.wait(120) == "done", seg.message
        up = arm.move_pose(start, duration=1.5)
        assert up.wait(60) == "done", up.message
        tool = arm.read("wm.kinematics")["T"]
        assert np.linalg.norm(tool[:3, 3] - start[:3, 3]) < 2e-3  # back where it began, 2 mm
        w = servo.new_buffer(1 << 16)
        n, _ = servo.read_new(w)
        w = w[:n]
        h = hw.new_buffer(1 << 16)
        m, _ = hw.read_new(h)
        h = h[:m]
    phases = set(np.unique(w["force_phase"]).tolist())
    assert {ForcePhase.APPROACH, ForcePhase.PRESS, ForcePhase.SLIDE, ForcePhase.RETRACT} <= phases
    assert not w["hold_reason"].any()  # never held
    # the press at its set point (the last half of the press phase), by MuJoCo's contact solution
    press_ticks = w["src_tick"][w["force_phase"] == ForcePhase.PRESS]
    steady = press_ticks[len(press_ticks) // 2 :]
    contact = h["contact_force"][np.isin(h["tick"], steady)]
    assert len(contact) > 100
    assert abs(float(np.mean(-contact[:, 2])) - 15.0) < 1.5  # 10 %
    slid = w["x"][w["force_phase"] == ForcePhase.SLIDE]
    assert abs(float(slid[-1, 0] - slid[0, 0]) - 0.05) < 5e-3


def test_a_segment_that_finds_no_surface_holds_there_and_the_next_command_goes_on_from_there() -> None:
    with stepped(force_idle()) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running", 60)
        start = arm.read("td.progress")["plan_end_T"].copy()
        seg = arm.force_segment(approach_max_travel_m=0.01, approach_speed_m_s=0.02)  # the table is 6 cm further
        assert seg.wait(60) == "aborted" and seg.message.startswith("no_contact: the arm holds where it happened")
        held = arm.read("td.progress")["plan_end_T"].copy()
        assert abs(held[2, 3] - (start[2, 3] - 0.01)) < 2e-3
        up = arm.move_pose(start, duration=1.0)
        assert up.wait(60) == "done", up.message


@pytest.mark.parametrize("config", [FORCE_IDLE])
def test_the_press_and_slide_example_runs_against_a_lockstep_run(config: Path) -> None:
    before = _segments()
    run = subprocess.Popen(
        [sys.executable, "-m", "nasrem", "run", str(config), "--lockstep", "--duration", "300",
         "--rerun", "off", "--quiet"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        with connect_when_running(before) as probe:
            run_id = probe.segment[len("nasrem_") :]
        ex = subprocess.run(
            [sys.executable, "examples/press_and_slide.py", run_id],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert ex.returncode == 0, ex.stdout + ex.stderr
        lines = ex.stdout.strip().splitlines()
        assert len(lines) == 3 and all(" done " in line for line in lines), ex.stdout
    finally:
        stop_run(run)
