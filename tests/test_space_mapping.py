"""The operator's set point between joint and Cartesian space (§2.2, §2.4.1): the mappings against finite
differences and a known joint path, and the issue's three reproductions (a world C_o on a joint plan in
teleoperation and shared control; a joint C_o on a Cartesian plan), which drove the arm at its limits
before they were refused, now mapped and tracked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.initial import with_start_configuration
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import Mode
from nasrem.td.space_mapping import CartesianToJoint, JointToCartesian
from nasrem.wm.kinematics import CoordinateSystem
from nasrem.wm.representations import so3_log, transform_from_xyz_rpy
from nasrem.wm.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
Q0 = np.array([0.1, 0.6, -1.9, 0.2, -0.9, 0.1])
A = np.array([0.3, 0.5, -0.4, 0.6, 0.2, -0.7])


def joint_path(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return Q0 + A * np.sin(t), A * np.cos(t), -A * np.sin(t)


def world_system(robot: Robot) -> CoordinateSystem:
    T_w = transform_from_xyz_rpy([-0.2, 0.0, 0.1], [0.0, 0.0, 0.3])
    return CoordinateSystem.for_robot(robot, "world", T_w, transform_from_xyz_rpy([0, 0, 0.05], [0, 0, 0]))


def test_joint_to_cartesian_against_central_differences() -> None:
    """ż_0 = J θ̇_0 and z̈_0 = J θ̈_0 + J̇ θ̇_0 are the pose's derivatives (1e-8; steps of 1e-5 s)."""
    robot = Robot.load("puma560")
    m, h = JointToCartesian(robot, world_system(robot)), 1e-5
    for t in (0.3, 0.7, 1.9):
        m.map(*joint_path(t))
        xd, xdd = m.xd.copy(), m.xdd.copy()
        m.map(*joint_path(t + h))
        Tp, xdp = m.T.copy(), m.xd.copy()
        m.map(*joint_path(t - h))
        Tm, xdm = m.T.copy(), m.xd.copy()
        twist = np.r_[(Tp[:3, 3] - Tm[:3, 3]) / (2 * h), so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)]
        assert np.abs(twist - xd).max() < 1e-8
        assert np.abs((xdp - xdm) / (2 * h) - xdd).max() < 1e-6


def test_cartesian_to_joint_follows_a_known_joint_path() -> None:
    """The pose, twist and acceleration of a joint path (up to 0.7 rad/s), fed one servo period at a time:
    one Newton step a cycle keeps θ on the path within 5e-6 rad (measured 1.2e-6: the step's quadratic
    residual), θ̇ and θ̈ within 1e-5 (measured 1.1e-6, 2.1e-6)."""
    robot = Robot.load("puma560")
    co = world_system(robot)
    fk, m = JointToCartesian(robot, co), CartesianToJoint(robot, co, w0=0.01, lambda_max=0.02)
    m.plan_in_co(*joint_path(0.0))
    worst = np.zeros(3)
    for k in range(1, 2001):
        q, qd, qdd = joint_path(k * 1e-3)
        fk.map(q, qd, qdd)
        m.map(fk.T, fk.xd, fk.xdd, q, qd, qdd)
        if k > 10:
            worst = np.maximum(worst, [np.abs(m.q - q).max(), np.abs(m.qd - qd).max(), np.abs(m.qdd - qdd).max()])
    assert worst[0] < 5e-6 and worst[1] < 1e-5 and worst[2] < 1e-5, worst


def _run(config: str, overrides: list[str], seconds: float = 2.0) -> np.ndarray:
    cfg = with_start_configuration(load_config(ROOT / "configs" / config, ["clock=lockstep", *overrides]))
    ticks = int(seconds * cfg["servo"]["rate_hz"])
    with InProcessNodeSet(cfg, "lockstep") as ns:
        servo = ns.gds.ring_reader("hist.servo", start="oldest")
        for k in range(ticks):
            ns.step(k)
        buf = servo.new_buffer(ticks + 8)
        return buf[: servo.read_new(buf)[0]]


@pytest.mark.parametrize("op", ["teleoperation", "shared"])
def test_a_world_operator_on_a_joint_plan_is_followed_by_inverse_kinematics(op: str) -> None:
    """puma.yaml with a world C_o (the issue: 0.131 rad RMS, 89 saturated demands with teleoperation):
    the operator's Cartesian set point is followed in joint space, within the joint plan's bounds."""
    s = _run("puma.yaml", [f"operator.algorithm={op}", "operator.C_o.kind=world"])
    robot = Robot.load("puma560")
    assert not (np.abs(s["tau_demand"]) > robot.torque_limits).any()
    assert (s["mode"] == Mode.RUNNING).all()
    err = np.max(np.abs(s["q_d"] - s["q"]), axis=1)
    assert float(np.sqrt(np.mean(err**2))) < 1e-3
    moved = np.abs(s["q_d"][-1] - s["q_d"][0]).max()
    assert moved > 0.01  # (the operator moved the set point: the test could fail)


def test_a_joint_operator_on_a_cartesian_plan_is_mapped_through_the_kinematics() -> None:
    """puma_teleop.yaml with a joint C_o (the issue: 3001 of 3001 cycles saturated, tool RMS 0.217 m)."""
    s = _run("puma_teleop.yaml", ["operator.C_o.kind=joint", "operator.script.amplitude=[0.05, 0.05, 0, 0, 0, 0]"])
    robot = Robot.load("puma560")
    assert not (np.abs(s["tau_demand"]) > robot.torque_limits).any()
    err = np.linalg.norm(s["x_d"] - s["x"], axis=1)
    assert float(np.sqrt(np.mean(err**2))) < 1e-3
    assert np.linalg.norm(s["x_d"][-1] - s["x_d"][0]) > 0.005


def test_the_coordinator_reads_the_operators_parameters() -> None:
    """§2.2: the operator passes C_o and Op_algorithm to World Modeling (wm.activation carries them)."""
    from nasrem.interfaces.vocabulary import CZ_KINDS, OP_ALGORITHMS

    cfg = with_start_configuration(
        load_config(
            ROOT / "configs" / "puma.yaml", ["clock=lockstep", "operator.algorithm=shared", "operator.C_o.kind=world"]
        )
    )
    with InProcessNodeSet(cfg, "lockstep") as ns:
        for k in range(50):
            ns.step(k)
        r = ns.gds.reader("wm.activation")
        v = r.new_value()
        r.read(v)
    assert int(v["op_algorithm"]) == OP_ALGORITHMS["shared"] and int(v["c_o_kind"]) == CZ_KINDS["world"]
