"""A Cartesian plan in C_z = end_effector (§4.1.2, §2.2 table 2): waypoints relative to the tool frame at the
start, so a plan says "along the tool's own z". The configuration resolves it to the world system whose
reference is that tool frame; a lockstep run from a turned start moves 5 cm along the start tool's z
(checked on the plant's true joint angles, through the description's own forward kinematics, itself
checked against Pinocchio's)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.description.robot_description import RobotDescription, available_robots, pose_from_xyz_rpy
from nasrem.errors import ConfigError
from nasrem.inprocess import InProcessNodeSet
from nasrem.wm.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
#: A start where the tool is turned about all three axes, away from the PUMA's singularities.
Q0 = [0.2, 0.3, -2.6, 0.4, -0.9, 0.3]
T_EE = pose_from_xyz_rpy(np.array([0.0, 0.0, 0.05]), np.zeros(3))
ALONG_Z = [
    "clock=lockstep",
    "td.C_z={kind: end_effector, T_w: null, T_ee: {xyz: [0, 0, 0.05], rpy: [0, 0, 0]}}",
    f"plant.initial_q={Q0}",
    "td.trajectory.waypoints=[[0, 0, 0, 0, 0, 0], [0, 0, 0.05, 0, 0, 0]]",
    "td.trajectory.segment_s=[1.0]",
    "td.trajectory.dwell_s=0.3",
]


@pytest.mark.parametrize("name", available_robots())
def test_the_descriptions_tool_pose_is_pinocchios(name: str) -> None:
    desc, robot = RobotDescription.load(name), Robot.load(name)
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = rng.uniform(-1.0, 1.0, desc.dof)
        np.testing.assert_allclose(desc.tool_pose(q), robot.forward_kinematics(q), rtol=0, atol=1e-12)


def test_the_plan_is_resolved_into_the_start_tool_frame() -> None:
    cfg = load_config(ROOT / "configs" / "puma_cartesian.yaml", ALONG_Z)
    cz = cfg["td"]["C_z"]
    assert cz["kind"] == "world" and cfg["C_z_given"]["kind"] == "end_effector"
    desc = RobotDescription.load("puma560")
    T_w = pose_from_xyz_rpy(np.array(cz["T_w"]["xyz"]), np.array(cz["T_w"]["rpy"]))
    # The first waypoint, the identity, is the tool at the start: T_w⁻¹ maps the reference frame into the base's.
    start = np.linalg.inv(desc.T_world_base) @ desc.tool_pose(np.array(Q0), T_EE)
    np.testing.assert_allclose(T_w @ start, np.eye(4), rtol=0, atol=1e-12)


def test_without_a_start_configuration_it_is_refused() -> None:
    overrides = [o for o in ALONG_Z if not o.startswith("plant.initial_q")] + ["plant.initial_q=null"]
    with pytest.raises(ConfigError) as err:
        load_config(ROOT / "configs" / "puma_cartesian.yaml", overrides)
    assert err.value.key == "plant.initial_q"


def test_five_centimetres_along_the_tools_z_from_a_turned_start() -> None:
    cfg = load_config(ROOT / "configs" / "puma_cartesian.yaml", ALONG_Z)
    with InProcessNodeSet(cfg, "lockstep") as ns:
        hw = ns.gds.ring_reader("hist.hw", start="oldest")
        buf = hw.new_buffer(4096)
        for k in range(1600):
            ns.step(k)
        n, _ = hw.read_new(buf)
    desc = RobotDescription.load("puma560")
    T0 = desc.tool_pose(np.array(Q0), T_EE)
    # the tool's z is not the world's: 5 cm along either end more than 5 mm apart, so the test tells them apart
    assert min(np.linalg.norm(0.05 * (T0[:3, 2] - s * np.eye(3)[2])) for s in (1, -1)) > 5e-3
    poses = [desc.tool_pose(q, T_EE) for q in buf[:n]["q_true"]]
    rel = np.array([T[:3, 3] for T in poses]) - T0[:3, 3]
    along = rel @ T0[:3, 2]
    lateral = np.linalg.norm(rel - np.outer(along, T0[:3, 2]), axis=1)
    assert along[-1] == pytest.approx(0.05, abs=1e-3)
    assert lateral.max() < 1e-3
    turn = max(np.arccos(np.clip((np.trace(T0[:3, :3].T @ T[:3, :3]) - 1) / 2, -1, 1)) for T in poses)
    assert turn < 2e-3  # the orientation stays the start's (1.03 mrad measured)


# ---- a configured Cartesian plan is followed by inverse kinematics before any process starts ----------
def _check(*overrides: str) -> None:
    from nasrem.run.robot_check import check_before_the_first_torque

    cfg = load_config(ROOT / "configs" / "puma_cartesian.yaml", list(overrides))
    check_before_the_first_torque({**cfg, "robot_check": False})


def test_a_cartesian_plan_through_a_singularity_or_too_fast_is_refused_naming_its_waypoints() -> None:
    """From puma_cartesian.yaml's own start (elbow bent to -1.9 rad, wrist flipped) 5 cm along the
    tool's z runs the elbow straight: refused (it ran with 7 mm RMS tool error before); from the turned
    start Q0 the same line is accepted; the shipped plan twenty times faster needs joint speeds beyond
    the PUMA's limits."""
    along_z = ["td.C_z.kind=end_effector", "td.trajectory.waypoints=[[0, 0, 0, 0, 0, 0], [0, 0, 0.05, 0, 0, 0]]"]
    with pytest.raises(ConfigError, match=r"td\.trajectory\.waypoints.*at 1\.\d\d s .*singularity"):
        _check(*along_z)
    _check(*along_z, f"plant.initial_q={Q0}")
    _check()
    with pytest.raises(ConfigError, match=r"td\.trajectory\.waypoints: at \d\.\d\d s the plan needs joint"):
        _check("td.trajectory.segment_s=[0.1]")
