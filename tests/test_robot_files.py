"""Any arm a user brings (the any-robot issue): URDF and MJCF robots through the world model, the plant
and the whole node set, with the self-test before the first torque.

The files are the tests' own (``tests/robots/``): a 6-DOF arm with a two-finger gripper (the second
finger a mimic joint, a continuous wrist joint, a Collada visual mesh MuJoCo cannot read) and a 3-DOF
MJCF arm in the layout of mujoco_menagerie (position servos, armature). The references: Pinocchio's
own reading of the whole file (the fingers at their locked positions) for the chain's kinematics;
MuJoCo's reading of the same file for the plant, against the world model, to 1e-9; finite
differences for the Jacobians.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from nasrem.cli import main
from nasrem.config import load_config
from nasrem.config.sections import run_sections
from nasrem.description.mjcf import load_plant
from nasrem.description.robot_description import RobotDescription
from nasrem.errors import ConfigError
from nasrem.run import run
from nasrem.run.robot_check import check_before_the_first_torque, run_checks
from nasrem.wm.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = Path(__file__).resolve().parent / "robots"
ARM6 = ROBOTS / "arm6_gripper.urdf"
ARM3 = ROBOTS / "arm3.xml"
CONFIGS = ROOT / "configs"


def arm6(**kw: Any) -> RobotDescription:
    return RobotDescription.load({"file": str(ARM6), "tip_link": "tool0", **kw})


def test_a_branching_urdf_without_a_tip_link_is_refused_with_the_candidates() -> None:
    with pytest.raises(ConfigError) as exc:
        RobotDescription.load(ARM6)
    assert exc.value.key == "robot.tip_link"
    assert "finger_left_link" in str(exc.value) and "finger_right_link" in str(exc.value)


def test_the_chain_of_a_urdf_is_its_arm_with_the_gripper_locked() -> None:
    desc = arm6(locked={"finger_left": 0.03})
    assert desc.joint_names() == ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]
    assert dict(desc.locked) == {"finger_left": 0.03, "finger_right": 0.03}  # the mimic follows
    lo, hi = desc.position_limits()
    assert np.isinf(lo[5]) and np.isinf(hi[5])  # wrist_3 is continuous: a revolute joint without limits
    assert desc.torque_limits().tolist() == [150, 150, 150, 28, 28, 28]  # the file's effort
    assert desc.velocity_limits()[0] == pytest.approx(3.15)
    assert any("acceleration limit" in n for n in desc.notes)  # what was defaulted is said
    # Kinematics against Pinocchio's reading of the whole file (fingers where they are locked)
    full = pin.buildModelFromUrdf(str(ARM6))
    data = full.createData()
    robot = Robot.from_description(desc)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-2.5, 2.5, 6)
        qf = pin.neutral(full)
        for name, x in [*zip(desc.joint_names(), q, strict=True), ("finger_left", 0.03), ("finger_right", 0.03)]:
            jm = full.joints[full.getJointId(name)]
            qf[jm.idx_q : jm.idx_q + jm.nq] = [np.cos(x), np.sin(x)] if jm.nq == 2 else [x]
        pin.framesForwardKinematics(full, data, qf)
        T_ref = data.oMf[full.getFrameId("tool0")].homogeneous
        np.testing.assert_allclose(robot.forward_kinematics(q), T_ref, atol=1e-12)
        # the locked gripper's mass is carried by the chain: gravity as the whole model's
        g_full = pin.computeGeneralizedGravity(full, data, qf)
        idx = [full.joints[full.getJointId(n)].idx_v for n in desc.joint_names()]
        np.testing.assert_allclose(robot.gravity(q), g_full[idx], atol=1e-10)


@pytest.mark.parametrize("robot", ["arm6", "arm3"])
def test_the_plant_is_mujocos_reading_of_the_same_file_and_agrees_with_the_model(robot: str) -> None:
    """MuJoCo's compile of the file: one torque motor per chain joint (the MJCF's position servos
    replaced), the off-chain joints gone, the Collada mesh left out; A and the bias against the world
    model to 1e-9 relative (measured ~1e-15), the tool site at the model's tool pose."""
    desc = arm6() if robot == "arm6" else RobotDescription.load(ARM3)
    model = load_plant(desc)
    assert model.nq == model.nu == desc.dof
    assert np.all(model.actuator_gainprm[:, 0] == 1.0) and np.all(model.actuator_biasprm == 0.0)
    if robot == "arm3":
        np.testing.assert_allclose(model.dof_armature, [0.05, 0.05, 0.02])  # the file's, MuJoCo's reading
        np.testing.assert_allclose(desc.armature(), [0.05, 0.05, 0.02])  # the file's, Pinocchio's reading
        np.testing.assert_allclose(desc.torque_limits(), [60, 60, 20])  # the servos' forcerange
        np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], [60, 60, 20])
    wm = Robot.from_description(desc)
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "wrist_ft")
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, qd = rng.uniform(-1.5, 1.5, desc.dof), rng.uniform(-1, 1, desc.dof)
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(model, data)
        M = np.zeros((desc.dof, desc.dof))
        mujoco.mj_fullM(model, data, M)
        A = wm.inertia(q)
        assert np.abs(M - A).max() <= 1e-9 * np.abs(A).max()
        b = wm.coriolis(q, qd) @ qd + wm.gravity(q)
        assert np.abs(data.qfrc_bias - b).max() <= 1e-9 * max(np.abs(b).max(), 1.0)
        np.testing.assert_allclose(data.site_xpos[site], wm.forward_kinematics(q)[:3, 3], atol=1e-12)
    assert all(c.ok for c in run_checks(desc)), [c for c in run_checks(desc) if not c.ok]


def test_the_self_test_stops_a_description_whose_plant_and_model_differ(tmp_path: Path) -> None:
    """The description's upper arm 10 % heavier than the file says (an edited description, a stale
    file): the world model and the plant differ, and the run stops before its first torque naming it."""
    desc = arm6()
    heavier = dataclasses.replace(desc.links[1], mass=desc.links[1].mass * 1.1)
    wrong = dataclasses.replace(desc, links=(desc.links[0], heavier, *desc.links[2:]))
    failed = {c.name: c.detail for c in run_checks(wrong) if not c.ok}
    assert "inertia A" in failed and "bias C qd + g" in failed
    cfg = load_config(CONFIGS / "any_robot.yaml", [f"robot.file={ARM6}", "robot.tip_link=tool0"])
    with pytest.raises(ConfigError, match="failed its self-test before the first torque: inertia A"):
        check_before_the_first_torque(cfg, wrong)
    cfg["robot_check"] = False
    check_before_the_first_torque(cfg, wrong)  # an expert's skip


def test_shipped_robots_pass_their_self_test_and_stanford_its_kinematics() -> None:
    for name in ("puma560", "panda"):
        assert all(c.ok for c in run_checks(RobotDescription.load(name)))
    checks = {c.name: c for c in run_checks(RobotDescription.load("stanford"))}
    assert checks["Jacobian (world)"].ok and checks["Jacobian (end_effector)"].ok
    assert "kinematics only" in checks["dynamics"].detail


def test_a_tool_with_a_mass_and_no_inertia_passes_the_self_test() -> None:
    """The model and the plant give such a tool the same near point-mass inertia (it failed 'inertia A'
    at 1.4e-6 relative, the plant's MuJoCo body having one and the model none)."""
    tool = {"xyz": [0, 0, 0.103], "rpy": [0, 0, -0.7853981633974483], "mass": 2.0, "com": [0, 0, 0.05]}
    desc = RobotDescription.load({"description": "panda", "tool": tool})
    failed = [c.name for c in run_checks(desc) if not c.ok]
    assert failed == []


def test_robot_check_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "check", str(ARM6), "--tip-link", "tool0"]) == 0
    out = capsys.readouterr().out
    assert "arm6_gripper: 6 joints" in out and "FAIL" not in out and "ok   inertia A" in out
    assert main(["robot", "check", str(ARM6)]) == 2  # branching, no tip link: exit 2 and the candidates
    assert "finger_left_link" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("content", "key", "says"),
    [
        (None, "robot.file", "no such"),
        ("<robot name='x'><link name='a'>", "robot", "not a readable XML file"),
        ("this is not XML", "robot", "not a readable XML file"),
        ("<mujoco><worldbody><body><freejoint/><inertial mass='1' pos='0 0 0' diaginertia='1 1 1'/>"
         "</body></worldbody></mujoco>", "robot", "a floating base"),
        ("<mujoco><worldbody><body name='a'><joint name='j' type='ball'/><inertial mass='1' pos='0 0 0' "
         "diaginertia='1 1 1'/></body></worldbody></mujoco>", "robot", "ball joint"),
        ("<mujoco><worldbody><body name='a'><joint name='j'/><inertial mass='1' pos='0 0 0' diaginertia='1 1 1'/>"
         "</body></worldbody><equality><connect body1='a' anchor='0 0 0'/></equality></mujoco>",
         "robot", "closed kinematic loop"),
    ],
    ids=["missing", "truncated", "not-xml", "floating-base", "ball-joint", "closed-loop"],
)  # fmt: skip
def test_a_bad_robot_file_gets_exit_2_naming_the_key(
    tmp_path: Path, content: str | None, key: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / ("arm.urdf" if content is None or content.startswith(("<robot", "this")) else "arm.xml")
    if content is not None:
        path.write_text(content)
    with pytest.raises(ConfigError) as exc:
        RobotDescription.load({"file": str(path)})
    assert exc.value.key == key and says in str(exc.value)
    before = set(os.listdir("/dev/shm"))
    code = main(["run", str(CONFIGS / "any_robot.yaml"), "--set", f"robot={path}", "--lockstep", "--rerun", "off"])
    err = capsys.readouterr().err
    assert code == 2 and says in err and "Traceback" not in err
    assert set(os.listdir("/dev/shm")) <= before


def test_a_plant_mujoco_refuses_is_refused_before_any_process_starts(tmp_path: Path, capsys) -> None:
    """A URDF whose moving link has no mass: Pinocchio reads it (a kinematics-only arm), MuJoCo's
    compiler refuses the moving massless body; under pd (no dynamics needed) the run ends with exit 2."""
    text = ARM6.read_text().replace(
        '<inertial><origin xyz="0 0 0.196"/><mass value="2.33"/><inertia ixx="0.0312" iyy="0.0312" izz="0.0041" '
        'ixy="0" ixz="0" iyz="0"/></inertial>',
        "",
    )
    path = tmp_path / "massless.urdf"
    path.write_text(text)
    before = set(os.listdir("/dev/shm"))
    args = ["--set", f"robot.file={path}", "--set", "robot.tip_link=tool0", "--set", "td.servo_algorithm=pd"]
    code = main(["run", str(CONFIGS / "any_robot.yaml"), *args, "--lockstep", "--rerun", "off"])
    err = capsys.readouterr().err
    assert code == 2 and "MuJoCo refuses the plant" in err and "Traceback" not in err
    assert set(os.listdir("/dev/shm")) <= before


def test_stanford_is_refused_under_a_law_that_needs_dynamics(capsys) -> None:
    code = main(["run", str(CONFIGS / "any_robot.yaml"), "--set", "robot=stanford", "--lockstep", "--rerun", "off"])
    assert code == 2 and "td.servo_algorithm" in capsys.readouterr().err


def test_an_unknown_tip_link_lists_the_links() -> None:
    with pytest.raises(ConfigError) as exc:
        RobotDescription.load({"file": str(ARM6), "tip_link": "hand_link"})
    assert exc.value.key == "robot.tip_link" and "wrist_3_link" in str(exc.value)


def test_a_plan_beyond_the_robots_speed_limits_is_refused() -> None:
    cfg = load_config(CONFIGS / "puma.yaml", ["td.trajectory.segment_s=0.4"])
    with pytest.raises(ConfigError) as exc:
        check_before_the_first_torque(cfg)
    assert exc.value.key == "td.trajectory.segment_s" and "beyond its limit" in str(exc.value)


@pytest.mark.slow
@pytest.mark.parametrize(
    "robot",
    [[f"robot.file={ARM6}", "robot.tip_link=tool0"], [f"robot={ARM3}"], ["robot=puma560"], ["robot=panda"]],
    ids=["urdf-with-gripper", "mjcf", "puma560", "panda"],
)
def test_any_robot_runs_the_whole_node_set_under_computed_torque(robot: list[str], tmp_path: Path) -> None:
    """configs/any_robot.yaml in lockstep: the sweep made from the robot's own limits, computed torque,
    joint RMS error within 2 mrad, no torque-limit violation."""
    cfg = load_config(CONFIGS / "any_robot.yaml", robot)
    cfg["clock"] = "lockstep"
    s = run(cfg, 4.0, quiet=True)
    assert s["exit_code"] == 0, s["stop_reason"]
    assert s["tracking"]["rms_joint_error_rad"] <= 2e-3, json.dumps(s["tracking"])
    assert s["safety"]["torque_limit_violations"] == 0 and s["safety"]["saturation_cycles"] == 0


def test_pd_gains_made_from_the_arms_inertia() -> None:
    """td.gains.pd_omega: the executor's pd gains are diag(A(θ_0)) ω² and 2 diag(A(θ_0)) ω."""
    from nasrem.initial import initial_configuration
    from nasrem.inprocess import InProcessNodeSet
    from nasrem.td.td_node import ServoTaskDecompositionNode

    cfg = load_config(CONFIGS / "any_robot.yaml", [f"robot={ARM3}", "td.servo_algorithm=pd_gravity"])
    cfg["clock"] = "lockstep"
    with InProcessNodeSet(cfg, "lockstep", names=("executor",)) as ns:
        ex = ns.nodes[0][1]
        assert isinstance(ex, ServoTaskDecompositionNode)
        robot = Robot.load(cfg["robot"])
        A = np.diag(robot.inertia(initial_configuration(cfg, robot)))
        np.testing.assert_allclose(ex.executor.pd_kp, A * 30.0**2, rtol=1e-12)
        np.testing.assert_allclose(ex.executor.pd_kv, 2 * A * 30.0, rtol=1e-12)


# ---- the live view shows the robot's own meshes -------------------------------------------------------
def test_the_views_meshes_move_with_the_links_as_the_plants_do() -> None:
    """The STL the tests' URDF carries on wrist_3_link (a package:// path beside the file): in the
    view it is expressed in that link's frame; moved by the world model's forward kinematics it lands
    where the plant's MuJoCo geom is (float32 vertices: 1e-6 m)."""
    from nasrem.viewer.meshes import link_meshes

    robot = Robot.load({"file": str(ARM6), "tip_link": "tool0"})
    meshes = link_meshes(robot)
    assert [(m.link, m.vertices.shape, m.triangles.shape) for m in meshes] == [(5, (8, 3), (12, 3))]
    model = load_plant(robot.description)
    data = mujoco.MjData(model)
    g = next(i for i in range(model.ngeom) if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_MESH)
    mid = model.geom_dataid[g]
    verts = model.mesh_vert[model.mesh_vertadr[mid] : model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
    rng = np.random.default_rng(2)
    for _ in range(3):
        q = rng.uniform(-2, 2, 6)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        want = verts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        T = robot.frame_poses(q)["link6"]
        np.testing.assert_allclose(meshes[0].vertices @ T[:3, :3].T + T[:3, 3], want, atol=1e-6)
    assert link_meshes(Robot.load("puma560")) == []  # a YAML robot's plant has no meshes: lines only


def test_the_recording_carries_the_mesh_and_its_links_motion(tmp_path: Path) -> None:
    import rerun as rr
    from rerun.chunk import RrdReader

    from nasrem.initial import coordinate_system
    from nasrem.interfaces.records import record_dtypes
    from nasrem.viewer import blueprint as bp
    from nasrem.viewer.recorder import Recorder, RecorderSettings

    robot = Robot.load({"file": str(ARM6), "tip_link": "tool0"})
    cfg = load_config(CONFIGS / "any_robot.yaml", [f"robot.file={ARM6}", "robot.tip_link=tool0"])
    out = tmp_path / "mesh.rrd"
    rec = rr.RecordingStream("nasrem-test", recording_id="mesh-test")
    rec.save(str(out))
    r = Recorder(
        rec,
        robot,
        coordinate_system(robot, run_sections(cfg).td.C_z),
        True,
        False,
        ["arm"],
        RecorderSettings(1_000_000, False),
    )
    r.log_static()
    b = np.zeros(200, dtype=record_dtypes(6)["hist.servo"])
    b["tick"] = b["src_tick"] = np.arange(200)
    b["q"] = b["q_d"] = np.linspace(0, 1, 200)[:, None] * np.ones(6)
    r._log_scene(b, b["tick"])
    rec.flush()
    rec.disconnect()
    static, rows = set(), {}
    for chunk in RrdReader(out).store().stream():
        if chunk.is_static:
            static.add(chunk.entity_path)
        else:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert f"/{bp.ARM_MESHES}/link6/mesh0" in static
    assert rows[f"/{bp.ARM_MESHES}/link6"] == rows[f"/{bp.ARM_LINKS}"] > 0


@pytest.mark.parametrize("robot", [{"file": str(ARM6), "tip_link": "tool0"}, str(ARM3)], ids=["urdf", "mjcf"])
def test_a_file_robot_exports_its_plant_as_mjcf_and_a_urdf(robot: Any) -> None:
    r = Robot.load(robot)
    model = mujoco.MjModel.from_xml_string(r.to_mjcf())
    assert model.nq == model.nu == r.dof
    again = Robot.from_description(RobotDescription.load(robot))
    assert r.to_urdf().lstrip().startswith(("<?xml", "<robot")) and again.dof == r.dof
