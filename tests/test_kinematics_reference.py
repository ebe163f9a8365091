"""CzKinematics (a tool frame of its own in Pinocchio) against the straightforward composition in numpy.

The reference is the implementation CzKinematics had before it moved the tool point into the model:
the flange's Jacobian and placement from Pinocchio, then the tool-point shift v_tool = v_flange -
[lever]× ω, the pose T_ref_world · T_world_flange · T_ee and the C_z rotations, each written out.
Both must agree to rounding on random states of every shipped robot, in every kind of C_z, with the
robot's own and with other T_w / T_ee, including T_ee changed at run time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest

import nasrem
from nasrem.wm.kinematics import COORDINATE_SYSTEMS, CoordinateSystem, CzKinematics
from nasrem.wm.representations import transform_from_xyz_rpy

TOL = 1e-12  # [m], [-], [m/s], [N]: rounding only

T_W = transform_from_xyz_rpy([0.3, -0.2, 0.1], [0.1, 0.2, 0.3])
T_EE = transform_from_xyz_rpy([0.02, 0.05, 0.1], [0.3, -0.1, 0.2])


@dataclass
class Reference:
    T: np.ndarray
    J: np.ndarray
    z_dot: np.ndarray
    wrench: np.ndarray


def reference_cz(robot: nasrem.Robot, cz: CoordinateSystem, q: np.ndarray, qd: np.ndarray, w: np.ndarray) -> Reference:
    """T, J, ż and the wrench in C_z, composed in numpy from the flange frame (no tool frame in the model)."""
    model, data = robot.model, robot.model.createData()
    pin.computeJointJacobians(model, data, q)
    M = pin.updateFramePlacement(model, data, robot.flange_id)
    J_flange = pin.getFrameJacobian(model, data, robot.flange_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    T_wb = robot.T_world_base
    T_wb_inv = np.eye(4)
    T_wb_inv[:3, :3] = T_wb[:3, :3].T
    T_wb_inv[:3, 3] = -T_wb[:3, :3].T @ T_wb[:3, 3]
    T_ref_world = cz.T_w @ T_wb_inv
    R_ref = T_ref_world[:3, :3]
    lever = M.rotation @ cz.T_ee[:3, 3]  # flange → tool point, world axes
    T_world = np.eye(4)
    T_world[:3, :3] = M.rotation @ cz.T_ee[:3, :3]
    T_world[:3, 3] = M.translation + lever
    T = T_ref_world @ T_world
    skew = np.array([[0.0, -lever[2], lever[1]], [lever[2], 0.0, -lever[0]], [-lever[1], lever[0], 0.0]])
    J_world = np.vstack([J_flange[:3] - skew @ J_flange[3:], J_flange[3:]])
    R = T[:3, :3].T @ R_ref if cz.kind == "end_effector" else R_ref
    J = np.vstack([R @ J_world[:3], R @ J_world[3:]])
    z_dot = qd.copy() if cz.kind == "joint" else J @ qd
    wrench = np.concatenate([T[:3, :3] @ w[:3], T[:3, :3] @ w[3:]]) if cz.kind == "world" else w.copy()
    return Reference(T, J, z_dot, wrench)


def random_q(robot: nasrem.Robot, rng: np.random.Generator) -> np.ndarray:
    lo = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    return rng.uniform(lo, hi)


def assert_matches(k: CzKinematics, ref: Reference) -> None:
    np.testing.assert_allclose(k.T, ref.T, atol=TOL, rtol=0)
    np.testing.assert_allclose(k.J, ref.J, atol=TOL, rtol=0)
    np.testing.assert_allclose(k.z_dot, ref.z_dot, atol=TOL, rtol=0)
    np.testing.assert_allclose(k.wrench, ref.wrench, atol=TOL, rtol=0)


@pytest.mark.parametrize("kind", COORDINATE_SYSTEMS)
@pytest.mark.parametrize("name", ["puma560", "panda", "stanford"])
@pytest.mark.parametrize("frames", ["robot", "other"])
def test_cz_kinematics_matches_the_numpy_composition(name: str, kind: str, frames: str) -> None:
    robot = nasrem.load_robot(name)
    cz = CoordinateSystem.for_robot(robot, kind) if frames == "robot" else CoordinateSystem(kind, T_W, T_EE)
    k = CzKinematics(robot, cz)
    rng = np.random.default_rng(11)
    for _ in range(30):
        q, qd, w = random_q(robot, rng), rng.normal(size=robot.dof), rng.normal(size=6)
        k.update(q, qd, w)
        assert_matches(k, reference_cz(robot, cz, q, qd, w))
        T = k.T.copy()
        np.testing.assert_allclose(k.update_pose(q), T, atol=1e-14, rtol=0)


def test_a_run_time_change_of_C_z_moves_the_tool_frame_and_leaves_the_robot_model_alone() -> None:
    robot = nasrem.load_robot("panda")
    tool_before = robot.model.frames[robot.tool_id].placement.homogeneous.copy()
    frames_before = len(robot.model.frames)
    k = CzKinematics(robot, CoordinateSystem.for_robot(robot, "world"))
    rng = np.random.default_rng(12)
    cz_list = [
        CoordinateSystem("end_effector", np.eye(4), T_EE),
        CoordinateSystem("world", T_W, T_EE),
        CoordinateSystem("joint", T_W, np.eye(4)),
        CoordinateSystem.for_robot(robot, "world"),
    ]
    for cz in cz_list:
        k.set_coordinates(cz)
        for _ in range(5):
            q, qd, w = random_q(robot, rng), rng.normal(size=7), rng.normal(size=6)
            k.update(q, qd, w)
            assert_matches(k, reference_cz(robot, cz, q, qd, w))
    assert len(robot.model.frames) == frames_before
    np.testing.assert_array_equal(robot.model.frames[robot.tool_id].placement.homogeneous, tool_before)


def test_the_pose_read_from_pinocchio_returned_placement_gives_the_same_numbers() -> None:
    """Where the bindings do not give live views of ``data.oMf``, the update reads the returned SE3."""
    robot = nasrem.load_robot("panda")
    cz = CoordinateSystem("world", T_W, T_EE)
    live, copied = CzKinematics(robot, cz), CzKinematics(robot, cz)
    assert live._R_world_tool is not None  # this Pinocchio (the pinned one) gives live views
    copied._R_world_tool = copied._p_world_tool = None
    rng = np.random.default_rng(13)
    for _ in range(10):
        q, qd = random_q(robot, rng), rng.normal(size=7)
        live.update(q, qd)
        copied.update(q, qd)
        np.testing.assert_array_equal(live.T, copied.T)
        np.testing.assert_array_equal(live.J, copied.J)
