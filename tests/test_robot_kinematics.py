"""The shipped robots' kinematics against the published DH tables, finite differences and MuJoCo.

References are independent of the Pinocchio model: the DH tables transcribed from
robot-parameters.md (alpha ±π/2 where the table prints ±1.5708) and evaluated with
:mod:`nasrem.wm.dh`'s A-matrices; Jacobians against central finite differences of FK; the exported
MJCF's body poses from MuJoCo's own forward kinematics; the exported URDF loaded back by Pinocchio.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import nasrem
from nasrem.description.mjcf import WRIST_SITE, load_plant
from nasrem.wm.dh import chain_transform
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics
from nasrem.wm.representations import so3_log, transform_from_xyz_rpy

H = math.pi / 2
# (a, alpha, d, theta) rows as published (robot-parameters.md).
PUBLISHED = {
    "puma560": (
        "standard",
        "RRRRRR",
        [
            (0, H, 0.67183, 0),
            (0.4318, 0, 0, 0),
            (0.0203, -H, 0.15005, 0),
            (0, H, 0.4318, 0),
            (0, -H, 0, 0),
            (0, 0, 0, 0),
        ],
        np.eye(4),
    ),
    "stanford": (
        "standard",
        "RRPRRR",
        [(0, -H, 0.412, 0), (0, H, 0.154, 0), (0.0203, 0, 0, 0), (0, -H, 0, 0), (0, H, 0, 0), (0, 0, 0, 0)],
        np.eye(4),
    ),
    "panda": (
        "modified",
        "RRRRRRR",
        [
            (0, 0, 0.333, 0),
            (0, -H, 0, 0),
            (0, H, 0.316, 0),
            (0.0825, H, 0, 0),
            (-0.0825, -H, 0.384, 0),
            (0, H, 0, 0),
            (0.088, H, 0.107, 0),
        ],
        transform_from_xyz_rpy([0, 0, 0.103], [0, 0, -math.pi / 4]),
    ),
}
FK_TOL = 1e-9  # [m] and [-] (rotation-matrix entries)
FD_TOL = 1e-6  # central differences with h = 1e-6


def random_q(robot: nasrem.Robot, rng: np.random.Generator) -> np.ndarray:
    lo = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    return rng.uniform(lo, hi)


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_forward_kinematics_matches_published_dh_table(name: str) -> None:
    robot = nasrem.load_robot(name)
    convention, types, rows, T_tool = PUBLISHED[name]
    kinds = ["prismatic" if t == "P" else "revolute" for t in types]
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = random_q(robot, rng)
        T_ref = chain_transform(rows, q, convention, kinds) @ T_tool
        np.testing.assert_allclose(robot.forward_kinematics(q), T_ref, atol=FK_TOL, rtol=0)


def test_the_panda_tool_offset_is_the_published_hand_tcp() -> None:
    robot = nasrem.load_robot("panda")
    q = np.zeros(7)
    flange = robot.frame_poses(q)["flange"]
    tool = robot.forward_kinematics(q)
    np.testing.assert_allclose(np.linalg.inv(flange) @ tool, PUBLISHED["panda"][3], atol=1e-12)


def fd_jacobian_world(robot: nasrem.Robot, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    J = np.zeros((6, robot.dof))
    for i in range(robot.dof):
        dq = np.zeros(robot.dof)
        dq[i] = h
        Tp, Tm = robot.forward_kinematics(q + dq), robot.forward_kinematics(q - dq)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        J[3:, i] = so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
    return J


@pytest.mark.parametrize("name", ["puma560", "panda", "stanford"])
def test_jacobians_match_finite_differences(name: str) -> None:
    robot = nasrem.load_robot(name)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = random_q(robot, rng)
        J_fd = fd_jacobian_world(robot, q)
        np.testing.assert_allclose(robot.jacobian(q, "world"), J_fd, atol=FD_TOL)
        R = robot.forward_kinematics(q)[:3, :3]
        J_ee_fd = np.vstack([R.T @ J_fd[:3], R.T @ J_fd[3:]])
        np.testing.assert_allclose(robot.jacobian(q, "end_effector"), J_ee_fd, atol=FD_TOL)


def test_jacobian_rejects_unknown_frame() -> None:
    robot = nasrem.load_robot("puma560")
    with pytest.raises(ValueError, match="end_effector"):
        robot.jacobian(np.zeros(6), frame="base")


@pytest.mark.parametrize("kind", ["world", "end_effector", "joint"])
def test_cz_kinematics_with_other_T_w_and_T_ee(kind: str) -> None:
    """C_z with its own T_w, T_ee (table 2): pose is T_w · T_base_flange · T_ee and J matches FD of it."""
    robot = nasrem.load_robot("panda")
    T_w = transform_from_xyz_rpy([0.3, -0.2, 0.1], [0.1, 0.2, 0.3])
    T_ee = transform_from_xyz_rpy([0.0, 0.05, 0.1], [0.3, 0.0, 0.2])
    cz = CoordinateSystem(kind, T_w, T_ee)
    k = CzKinematics(robot, cz)
    rng = np.random.default_rng(3)
    q, qd = random_q(robot, rng), rng.normal(size=7)
    k.update(q, qd)
    T_expected = T_w @ robot.frame_poses(q)["flange"] @ T_ee  # the description's T_w is the identity
    np.testing.assert_allclose(k.T, T_expected, atol=1e-12)
    h = 1e-6
    J_fd = np.zeros((6, 7))
    T0 = k.T.copy()
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        k.update(q + dq, qd)
        Tp = k.T.copy()
        k.update(q - dq, qd)
        Tm = k.T.copy()
        J_fd[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        J_fd[3:, i] = so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
    if kind == "end_effector":
        R = T0[:3, :3]
        J_fd = np.vstack([R.T @ J_fd[:3], R.T @ J_fd[3:]])
    k.update(q, qd)
    np.testing.assert_allclose(k.J, J_fd, atol=FD_TOL)
    expected_zdot = qd if kind == "joint" else k.J @ qd
    np.testing.assert_allclose(k.z_dot, expected_zdot, atol=1e-12)


def test_cz_wrench_world_rotates_into_the_reference_frame() -> None:
    robot = nasrem.load_robot("puma560")
    k = CzKinematics(robot, CoordinateSystem.for_robot(robot, "world"))
    q = np.array([0.3, -0.5, 0.2, 0.4, 0.6, -0.3])
    w_tool = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    k.update(q, np.zeros(6), w_tool)
    R = robot.forward_kinematics(q)[:3, :3]
    np.testing.assert_allclose(k.wrench, np.concatenate([R @ w_tool[:3], R @ w_tool[3:]]), atol=1e-12)


@pytest.mark.parametrize("name", ["puma560", "panda", "stanford"])
def test_exported_mjcf_body_poses_equal_forward_kinematics(name: str) -> None:
    robot = nasrem.load_robot(name)
    assert robot.description is not None
    model = load_plant(robot.description)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(4)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, WRIST_SITE)
    for _ in range(10):
        q = random_q(robot, rng)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        T = robot.forward_kinematics(q)
        np.testing.assert_allclose(data.site_xpos[site], T[:3, 3], atol=FK_TOL)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), T[:3, :3], atol=FK_TOL)
        pin.forwardKinematics(robot.model, robot.data, q)
        for i in range(robot.dof):
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"link{i + 1}")
            M = robot.data.oMi[i + 1]
            np.testing.assert_allclose(data.xpos[body], M.translation, atol=FK_TOL)
            np.testing.assert_allclose(data.xmat[body].reshape(3, 3), M.rotation, atol=FK_TOL)


@pytest.mark.parametrize("name", ["puma560", "panda", "stanford"])
def test_exported_mjcf_steps_without_warnings(name: str) -> None:
    robot = nasrem.load_robot(name)
    model = mujoco.MjModel.from_xml_string(robot.to_mjcf())
    data = mujoco.MjData(model)
    for _ in range(200):
        mujoco.mj_step(model, data)
    assert all(w.number == 0 for w in data.warning), [(i, w.number) for i, w in enumerate(data.warning)]
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.parametrize("name", ["puma560", "panda"])
def test_exported_urdf_loads_back_into_the_same_model(name: str, tmp_path) -> None:
    robot = nasrem.load_robot(name)
    path = tmp_path / f"{name}.urdf"
    path.write_text(robot.to_urdf())
    again = nasrem.load_robot({"file": str(path), "tip_link": "tool"})  # (default: the last moving link)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = random_q(robot, rng)
        np.testing.assert_allclose(again.forward_kinematics(q), robot.forward_kinematics(q), atol=1e-12)
        # URDF carries no rotor inertia: compare the rigid-body part.
        M_rigid = robot.inertia(q) - np.diag(robot.model.armature)
        np.testing.assert_allclose(again.inertia(q), M_rigid, atol=1e-10)
        np.testing.assert_allclose(again.gravity(q), robot.gravity(q), atol=1e-10)


def test_cz_pose_only_update_matches_the_full_update() -> None:
    robot = nasrem.load_robot("puma560")
    cz = CoordinateSystem(
        "world",
        transform_from_xyz_rpy([0.1, 0.2, 0.0], [0.0, 0.0, 0.5]),
        transform_from_xyz_rpy([0, 0, 0.05], [0, 0, 0]),
    )
    full, pose = CzKinematics(robot, cz), CzKinematics(robot, cz)
    q = np.array([0.3, -0.4, 0.5, 0.2, -0.6, 0.1])
    full.update(q, np.zeros(6))
    np.testing.assert_allclose(pose.update_pose(q), full.T, atol=1e-14)


def test_the_cz_robot_model_keeps_gravity_physical_when_T_w_rotates() -> None:
    """robot_for_cz puts the world at the C_z reference; with a rotated T_w the joint gravity torques
    must not change (gravity turns with the frame)."""
    from nasrem.wm.nodes.common import robot_for_cz

    robot = nasrem.load_robot("puma560")
    T_w = transform_from_xyz_rpy([0.2, -0.1, 0.3], [0.4, -0.3, 0.9])
    cz = CoordinateSystem("world", T_w, np.eye(4))
    moved = robot_for_cz("puma560", cz)
    q = np.array([0.3, -0.4, 0.5, 0.2, -0.6, 0.1])
    np.testing.assert_allclose(moved.gravity(q), robot.gravity(q), atol=1e-10)
    np.testing.assert_allclose(moved.forward_kinematics(q), T_w @ robot.forward_kinematics(q), atol=1e-12)
