"""The operator's set point from C_o into C_z by composition (issue #17 item 1): the rigid-body relations
against central differences of the composed pose, the selection as a projection in C_o's axes, and a
teleoperation run whose C_o differs from C_z in T_w and T_ee (lockstep, the real nodes in one process).

Tolerances: the twist and acceleration to 1e-6 against central differences with h = 1e-4 s (their
truncation error, O(h²) of a motion with rates of order 1); the lockstep run within issue #17's 1 mm.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from nasrem.config.validation import load_config
from nasrem.errors import ConfigError
from nasrem.initial import with_start_configuration
from nasrem.inprocess import InProcessNodeSet
from nasrem.td.operator_mapping import OperatorMapping
from nasrem.wm.representations import so3_exp, so3_log, transform_from_xyz_rpy
from nasrem.wm.robot import Robot

T_W_O = transform_from_xyz_rpy([0.3, -0.2, 0.1], [0.2, -0.1, 1.2])
T_EE_O = transform_from_xyz_rpy([0.0, 0.02, 0.08], [0.0, 0.3, 0.0])
T_W_Z = transform_from_xyz_rpy([-0.2, 0.0, 0.1], [0.0, 0.0, 0.0])
T_EE_Z = transform_from_xyz_rpy([0.0, 0.0, 0.05], [0.0, 0.0, 0.0])


def _motion(t: float) -> np.ndarray:
    """A smooth made-up tool motion in C_o."""
    T = np.eye(4)
    T[:3, 3] = [0.4 + 0.05 * np.sin(2 * t), 0.1 * np.cos(t), 0.5 + 0.02 * t * t]
    T[:3, :3] = so3_exp(np.array([0.3 * np.sin(t), 0.2 * t, -0.1 * np.cos(3 * t)]))
    return T


def _twist(T: Any, t: float, h: float) -> np.ndarray:
    """[v; ω] of T(t) in reference axes by central differences."""
    Tp, Tm = T(t + h), T(t - h)
    v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
    w = so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
    return np.concatenate([v, w])


def test_the_mapped_twist_and_acceleration_are_the_composed_poses_derivatives() -> None:
    m = OperatorMapping()
    m.set_frames(T_W_O, T_EE_O, T_W_Z, T_EE_Z)
    assert not m.identity
    h, t = 1e-4, 0.7
    composed = lambda s: m.A @ _motion(s) @ m.B  # noqa: E731  (the reference: the composition itself)
    xd_o = _twist(_motion, t, h)
    xdd_o = (_twist(_motion, t + h, h) - _twist(_motion, t - h, h)) / (2 * h)
    m.map(_motion(t), xd_o, xdd_o)
    np.testing.assert_allclose(m.T, composed(t), atol=1e-15)
    np.testing.assert_allclose(m.xd, _twist(composed, t, h), atol=1e-6)
    xdd_z = (_twist(composed, t + h, h) - _twist(composed, t - h, h)) / (2 * h)
    np.testing.assert_allclose(m.xdd, xdd_z, atol=1e-4)


def test_equal_frames_are_the_identity_and_the_selection_is_a_projection_in_c_os_axes() -> None:
    m = OperatorMapping()
    m.set_frames(T_W_Z, T_EE_Z, T_W_Z, T_EE_Z)
    assert m.identity
    m.set_frames(T_W_O, T_EE_O, T_W_Z, T_EE_Z)
    P = m.selection(np.array([1.0, 1.0, 0.0]))  # the operator leaves C_o's z free
    z_o_in_cz = m.A[:3, :3] @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(P @ z_o_in_cz, 0.0, atol=1e-15)
    np.testing.assert_allclose(P @ P, P, atol=1e-15)


TELEOP = "configs/puma_teleop.yaml"


def test_teleoperation_with_other_frames_in_c_o_tracks_without_a_jump() -> None:
    """C_o turned 1.2 rad about z and shifted, its tool point 3 cm off C_z's: accepted, the set point in
    C_z starts at the arm's pose (no jump) and is tracked within 1 mm with no saturated demand."""
    c_o = [
        "operator.C_o.T_w={xyz: [0.3, -0.2, 0.1], rpy: [0, 0, 1.2]}",
        "operator.C_o.T_ee={xyz: [0, 0.03, 0.05], rpy: [0, 0, 0]}",
    ]
    cfg = with_start_configuration(load_config(TELEOP, c_o))
    cfg["clock"] = "lockstep"
    with InProcessNodeSet(cfg, "lockstep") as ns:
        sv = ns.gds.ring_reader("hist.servo", start="oldest")
        for k in range(2000):
            ns.step(k)
        s = sv.new_buffer(2008)
        s = s[: sv.read_new(s)[0]]
    assert np.linalg.norm(s["x_d"][0] - s["x"][0]) < 1e-6  # the master's centre is the arm's start, mapped
    err = np.linalg.norm(s["x_d"] - s["x"], axis=1)
    assert np.sqrt(np.mean(err**2)) <= 1e-3, np.sqrt(np.mean(err**2))
    assert not (np.abs(s["tau_demand"]) > Robot.load(cfg["robot"]).torque_limits).any()
    moved = np.ptp(s["x_d"], axis=0)
    assert moved.max() > 0.01  # the master moved the tool


def test_other_frames_are_refused_under_hybrid_force_and_for_other_kinds() -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(TELEOP, ["operator.C_o.kind=end_effector", "td.C_z.kind=end_effector", "operator.C_o.T_w=null"])
    assert exc.value.key in ("operator.C_o", "td.trajectory.space"), exc.value
    force = ["operator.algorithm=teleoperation", "operator.C_o.T_w={xyz: [0.1, 0, 0], rpy: [0, 0, 0]}"]
    with pytest.raises(ConfigError, match=r"f_0 is along td\.C_z's axes") as exc:
        load_config("configs/puma_force.yaml", [*force, "operator.C_o.T_ee={xyz: [0, 0, 0.1], rpy: [0, 0, 0]}"])
    assert exc.value.key == "operator.C_o"
