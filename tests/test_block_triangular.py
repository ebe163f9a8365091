"""The block-triangular inverse (§4.1.2) for arms with a spherical wrist: the wrist centre found from the
description's joint axes, J⁻¹ through the wrist-centre Jacobian against numpy's inverse of the tool
Jacobian (1e-9, relative), in world and end-effector C_z with a tool beyond the wrist, and the
kinematics support taking it in a lockstep run."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.description.robot_description import RobotDescription
from nasrem.errors import ConfigError
from nasrem.inprocess import InProcessNodeSet
from nasrem.wm.inverses import BlockTriangularInverse
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics
from nasrem.wm.representations import transform_from_xyz_rpy
from nasrem.wm.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
TOOL = transform_from_xyz_rpy([0.02, -0.01, 0.12], [0.3, -0.2, 0.5])  # a tool beyond the wrist, turned
T_W = transform_from_xyz_rpy([0.1, 0.2, -0.3], [0.0, 0.4, 1.0])


def puma_with_tool() -> Robot:
    return Robot.from_description(dataclasses.replace(RobotDescription.load("puma560"), T_flange_tool=TOOL))


def lever(robot: Robot, kin: CzKinematics) -> np.ndarray:
    """The tool point's offset from the wrist centre in J's axes (the kinematics support's rule)."""
    desc = robot.description
    assert desc is not None
    centre = desc.wrist_centre()
    assert centre is not None
    X = desc.link_in_joint(desc.dof - 1) @ kin.cz.T_ee
    r_tool = X[:3, :3].T @ (X[:3, 3] - centre)
    return r_tool if kin.cz.kind == "end_effector" else kin.T[:3, :3] @ r_tool


def test_the_wrist_centre_is_where_the_last_three_axes_meet() -> None:
    puma = RobotDescription.load("puma560")
    centre = puma.wrist_centre()
    assert centre is not None and np.abs(centre).max() < 1e-12  # the PUMA's joints 4-6 meet at frame 6's origin
    assert RobotDescription.load("panda").wrist_centre() is None  # an offset wrist
    assert RobotDescription.load("stanford").wrist_centre() is not None


@pytest.mark.parametrize("kind", ["world", "end_effector"])
def test_block_triangular_is_the_inverse_away_from_singularities(kind: str) -> None:
    robot = puma_with_tool()
    kin = CzKinematics(robot, CoordinateSystem.for_robot(robot, kind, T_W if kind == "world" else None))
    bt = BlockTriangularInverse(w0=0.01)
    rng = np.random.default_rng(5)
    taken = 0
    for _ in range(200):
        q = rng.uniform(-2.5, 2.5, 6)
        kin.update(q, np.zeros(6))
        if bt.update(kin.J, lever(robot, kin)):
            taken += 1
            ref = np.linalg.inv(kin.J)
            assert np.abs(bt.J_inv - ref).max() <= 1e-9 * np.abs(ref).max()
            assert bt.w == pytest.approx(abs(np.linalg.det(kin.J)), rel=1e-9)
    assert taken > 100


def test_near_a_singularity_it_leaves_the_inverse_to_the_damped_one() -> None:
    robot = puma_with_tool()
    kin = CzKinematics(robot, CoordinateSystem.for_robot(robot, "world"))
    kin.update(np.array([0.3, -0.5, 0.4, 0.2, 1e-4, 0.1]), np.zeros(6))  # θ5 ≈ 0: joints 4 and 6 aligned
    assert not BlockTriangularInverse(w0=0.01).update(kin.J, lever(robot, kin))


def test_a_robot_without_a_spherical_wrist_is_refused() -> None:
    with pytest.raises(ConfigError) as err:
        load_config(ROOT / "configs" / "panda_redundant.yaml", ["wm.kinematics.inverse=block_triangular"])
    assert err.value.key == "wm.kinematics.inverse" and "spherical wrist" in str(err.value)


def test_the_kinematics_support_publishes_the_block_triangular_inverse() -> None:
    """puma_cartesian.yaml in lockstep: every undamped sample's J_inv is J⁻¹ (1e-9), and the tool tracks
    as with the damped inverse."""
    rms = {}
    for inverse in ("singularity_robust", "block_triangular"):
        cfg = load_config(
            ROOT / "configs" / "puma_cartesian.yaml", ["clock=lockstep", f"wm.kinematics.inverse={inverse}"]
        )
        with InProcessNodeSet(cfg, "lockstep") as ns:
            kin = ns.gds.reader("wm.kinematics")
            value = kin.new_value()
            servo = ns.gds.ring_reader("hist.servo", start="oldest")
            checked = 0
            for k in range(1500):
                ns.step(k)
                if k % 50 == 0 and kin.read(value).seq and float(value["damping"]) == 0.0:
                    ref = np.linalg.inv(value["J"])
                    assert np.abs(value["J_inv"] - ref).max() <= 1e-9 * np.abs(ref).max()
                    checked += 1
            buf = servo.new_buffer(4096)
            n, _ = servo.read_new(buf)
        assert checked > 20
        rms[inverse] = float(np.sqrt(np.mean(np.sum(buf[:n]["e_x"][:, :3] ** 2, axis=1))))
    assert rms["block_triangular"] == pytest.approx(rms["singularity_robust"], rel=1e-3), rms
