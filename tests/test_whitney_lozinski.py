"""Whitney–Lozinski robot descriptions (§5.1): ``convention: whitney_lozinski``, and the shipped W-L PUMA
(``robots/puma560_wl``, made by scripts/whitney_lozinski_puma.py) against the DH PUMA: forward kinematics,
Jacobian and dynamics of the model (Pinocchio), and the plant (MuJoCo), to 1e-9. The description's W-L
frames are checked against the note's W matrix (nasrem.wm.dh.w_matrix), an implementation of its own."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from nasrem.description.robot_description import RobotDescription
from nasrem.errors import ConfigError
from nasrem.hw.sim_arm import PlantOptions, SimulatedArm
from nasrem.wm.dh import w_matrix
from nasrem.wm.representations import transform_from_xyz_rpy
from nasrem.wm.robot import Robot
from nasrem.yaml_file import read_yaml

ROOT = Path(__file__).resolve().parents[1]
WL_YAML = ROOT / "robots" / "puma560_wl" / "puma560_wl.yaml"
TOL = 1e-9
RNG = np.random.default_rng(11)
SAMPLES = [(RNG.uniform(-1.5, 1.5, 6), RNG.uniform(-2, 2, 6), RNG.uniform(-5, 5, 6)) for _ in range(20)]


def test_the_wl_frames_are_the_notes_w_matrices() -> None:
    """T_world_tool(q) = T_base · Π W(θ_i + q_i, y_i, z_i, φ_i, Ω_i, Ψ_i) · T_tool from the YAML's numbers."""
    data = read_yaml(WL_YAML)
    robot = Robot.load("puma560_wl")
    base = transform_from_xyz_rpy(data["base"]["xyz"], data["base"]["rpy"])
    tool = transform_from_xyz_rpy(data["tool"]["xyz"], data["tool"]["rpy"])
    for q, _, _ in SAMPLES:
        T = base.copy()
        for qi, row in zip(q, data["links"], strict=True):
            T = T @ w_matrix(row["theta"] + qi, row["y"], row["z"], row["phi"], row["omega"], row["psi"])
        np.testing.assert_allclose(robot.forward_kinematics(q), T @ tool, rtol=0, atol=TOL)


def test_the_wl_puma_is_the_dh_puma() -> None:
    dh, wl = Robot.load("puma560"), Robot.load("puma560_wl")
    for q, qd, qdd in SAMPLES:
        np.testing.assert_allclose(wl.forward_kinematics(q), dh.forward_kinematics(q), rtol=0, atol=TOL)
        np.testing.assert_allclose(wl.jacobian(q), dh.jacobian(q), rtol=0, atol=TOL)
        np.testing.assert_allclose(wl.inertia(q), dh.inertia(q), rtol=0, atol=TOL)
        np.testing.assert_allclose(wl.gravity(q), dh.gravity(q), rtol=0, atol=TOL)
        np.testing.assert_allclose(wl.inverse_dynamics(q, qd, qdd), dh.inverse_dynamics(q, qd, qdd), rtol=0, atol=1e-8)


def test_the_wl_pumas_plant_is_the_dh_pumas() -> None:
    """MuJoCo from the W-L description: the same joint-space inertia and tool pose as from the DH one."""
    arms = [SimulatedArm(RobotDescription.load(n), PlantOptions(), np.zeros(6)) for n in ("puma560", "puma560_wl")]
    for q, _, _ in SAMPLES[:5]:
        M, poses = [], []
        for arm in arms:
            arm.reset(q)
            m, d = arm.model, arm.data
            mujoco.mj_forward(m, d)
            full = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, full)
            M.append(full[:6, :6])
            poses.append(d.xpos[m.nbody - 1].copy())
        np.testing.assert_allclose(M[1], M[0], rtol=0, atol=TOL)
        np.testing.assert_allclose(poses[1], poses[0], rtol=0, atol=TOL)


def test_a_wl_description_is_checked_row_by_row() -> None:
    data = copy.deepcopy(read_yaml(WL_YAML))
    del data["links"][1]["psi"]
    data["links"][2]["a"] = 0.1
    data["links"][3]["joint"] = "prismatic"
    with pytest.raises(ConfigError) as err:
        RobotDescription.from_dict(data)
    text = str(err.value)
    assert "links[1].psi: missing" in text and "links[2].a: unknown key" in text
    assert "links[3].joint: a Whitney-Lozinski link is revolute" in text
    assert math.isclose(RobotDescription.from_dict(read_yaml(WL_YAML)).links[1].theta, math.pi / 2)
