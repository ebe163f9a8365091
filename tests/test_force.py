"""Force control: the hybrid law against closed forms, the wrench chain against MuJoCo's own contact
force, the force task's phases and safety events, and configs/puma_force.yaml end to end (lockstep).

Tolerances: the law's formula to 1e-9 (the same arithmetic); the point mass's steady force to 1e-6 N;
the wrench chain to 0.05 N and 5e-4 N m (the tool's inertial load and the arm's residual motion while
pressing, both well below them); the end-to-end bounds are issue #16's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from nasrem.config.sections import ForceConfig, GainsConfig, section_of
from nasrem.config.validation import load_config, validate_section
from nasrem.description.environment import parse_environment
from nasrem.description.robot_description import RobotDescription
from nasrem.errors import ConfigError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.hw.sim_arm import PlantOptions, SimulatedArm
from nasrem.initial import with_start_configuration
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import FAULT_DROPOUT, FAULT_GAUGE, ForcePhase, HoldReason, Mode
from nasrem.requests import send_request
from nasrem.run.force_metrics import ForceRecorder, force_metrics
from nasrem.run.runner import run_duration_s
from nasrem.td.executor import ServoExecutor, ServoInputs
from nasrem.td.force_task import ForceTask, ForceTaskParams
from nasrem.wm.contact_wrench import ContactWrench
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics
from nasrem.wm.representations import transform_from_xyz_rpy
from nasrem.wm.robot import Robot
from nasrem.wm.wrist_sensor import wrist_sensor

FORCE_CONFIG = "configs/puma_force.yaml"
GAINS = {
    "kp": [100.0] * 6, "kv": [20.0] * 6, "kp_cartesian": [400.0] * 6, "kv_cartesian": [40.0] * 6,
    "k_posture": 0.0, "pd_kp": [1.0] * 6, "pd_kv": [1.0] * 6, "kf_force": 0.3, "ki_force": 50.0, "kv_force": 20.0,
}  # fmt: skip


def _typed(gains: dict[str, Any]) -> GainsConfig:
    """``td.gains`` with these values, the schema's defaults for the rest."""
    return section_of(GainsConfig, validate_section("td", {"gains": gains})["gains"])


def _executor(dof: int = 6, gains: dict[str, Any] | None = None) -> ServoExecutor:
    return ServoExecutor(
        dof, "hybrid_force", _typed(gains or GAINS), np.full(dof, 1e6), np.ones(dof), np.zeros(dof), 1e-3
    )


def _cartesian_inputs(rng: np.random.Generator, dof: int = 6) -> ServoInputs:
    """Inputs of a 'Cartesian robot' (J = I) with a random SPD Λ and random state, set point and wrench."""
    x = ServoInputs(dof)
    x.J[:] = np.eye(6)
    M = rng.normal(size=(6, 6))
    x.Lambda[:] = M @ M.T + 6 * np.eye(6)
    x.mu[:] = rng.normal(size=6)
    x.p[:] = rng.normal(size=6)
    x.T[:3, 3] = rng.normal(size=3) * 0.01
    x.T_d[:3, 3] = x.T[:3, 3] + rng.normal(size=3) * 0.001
    x.qd[:] = rng.normal(size=6) * 0.01
    x.xd_d[:] = rng.normal(size=6) * 0.01
    x.xdd_d[:] = rng.normal(size=6) * 0.1
    x.wrench[:] = rng.normal(size=6) * 5
    x.f_d[:3] = x.force_direction * 20.0
    return x


# ---- the law ------------------------------------------------------------------------------------------
def test_without_force_direction_the_law_is_the_operational_space_one() -> None:
    rng = np.random.default_rng(1)
    x = _cartesian_inputs(rng)
    hybrid = _executor()
    ops = ServoExecutor(6, "operational_space", _typed(GAINS), np.full(6, 1e6), np.ones(6), np.zeros(6), 1e-3)
    np.testing.assert_allclose(hybrid.compute(x, HoldReason.NONE), ops.compute(x, HoldReason.NONE), atol=1e-9)


def test_the_hybrid_law_is_khatibs_form_along_the_force_direction() -> None:
    """F = Λ (Ω a - Ω̄ kv_f ẋ) + Ω̄ (f_d + kf e_f + ki dt e_f) + μ + p, τ = Jᵀ F with J = I (one cycle)."""
    rng = np.random.default_rng(2)
    x = _cartesian_inputs(rng)
    x.force_direction[:] = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    x.f_d[:3] = x.force_direction * 20.0
    x.force_controlled = True
    ex = _executor()
    tau = ex.compute(x, HoldReason.NONE).copy()
    g = GAINS
    e = np.zeros(6)
    e[:3] = x.T_d[:3, 3] - x.T[:3, 3]  # (T and T_d share their rotation: the orientation error is 0)
    xd = x.qd
    a = g["kp_cartesian"][0] * e + g["kv_cartesian"][0] * (x.xd_d - xd) + x.xdd_d
    Ob = np.zeros((6, 6))
    Ob[:3, :3] = np.outer(x.force_direction, x.force_direction)
    Om = np.eye(6) - Ob
    e_f = Ob @ (x.f_d - x.wrench)
    F = x.Lambda @ (Om @ a - Ob @ (g["kv_force"] * xd)) + Ob @ x.f_d + g["kf_force"] * e_f
    F += g["ki_force"] * 1e-3 * e_f + x.mu + x.p
    np.testing.assert_allclose(tau, F, rtol=0, atol=1e-9)


def test_a_point_mass_against_a_spring_wall_settles_at_the_force_set_point() -> None:
    """Closed loop: a 2 kg point mass (3 translations, J = I, Λ = m I) pushed along -z into a wall of
    stiffness 2e4 N/m while the law holds x and y at their set points: the wall's force settles at f_d
    (the integral leaves no steady error) and the position directions at zero error."""
    m, k_wall, dt = 2.0, 2e4, 1e-3
    gains = {**GAINS, "kf_force": 0.5, "ki_force": 20.0, "kv_force": 60.0}
    per_joint = ("kp", "kv", "pd_kp", "pd_kv")
    ex = _executor(3, {k: (v[:3] if k in per_joint else v) for k, v in gains.items()})
    x = ServoInputs(3)
    x.J[:3, :3] = np.eye(3)
    x.Lambda[:] = m * np.eye(6)
    x.force_controlled = True
    x.f_d[:3] = x.force_direction * 10.0
    x.T_d[:3, 3] = (0.01, -0.02, 0.0)
    pos, vel = np.zeros(3), np.zeros(3)
    for _ in range(4000):
        wall = k_wall * max(0.0, -pos[2])  # the mass's push on the wall, along -z (the force direction)
        x.T[:3, 3] = pos
        x.qd[:] = vel
        x.wrench[:3] = (0.0, 0.0, -wall)
        tau = ex.compute(x, HoldReason.NONE)
        acc = (tau + np.array([0.0, 0.0, wall])) / m  # the wall pushes back along +z
        vel += acc * dt
        pos += vel * dt
    assert k_wall * -pos[2] == pytest.approx(10.0, abs=1e-6)
    np.testing.assert_allclose(pos[:2], x.T_d[:2, 3], atol=1e-6)


def test_after_a_lost_contact_the_hold_is_the_position_law_at_the_latched_pose() -> None:
    """A position hold (contact lost, no contact) is the law with no force direction: τ equals the
    operational-space law's on the same (latched) set point, whatever the force task had asked."""
    rng = np.random.default_rng(3)
    x = _cartesian_inputs(rng)
    x.force_controlled = True
    ex = _executor()
    tau = ex.compute(x, HoldReason.CONTACT_LOST).copy()
    assert ex.mode == Mode.HOLD and ex.hold_reason == HoldReason.CONTACT_LOST and not x.force_controlled
    ops = ServoExecutor(6, "operational_space", _typed(GAINS), np.full(6, 1e6), np.ones(6), np.zeros(6), 1e-3)
    np.testing.assert_allclose(tau, ops.compute(x, HoldReason.NONE), atol=1e-9)


# ---- the wrench chain ---------------------------------------------------------------------------------
def test_the_wrench_chain_gives_mujocos_contact_force_with_an_offset_tool_and_a_rotated_sensor() -> None:
    """Gauges (the plant's sensor model) → SP's calibration → the world model's contact wrench at C_z's
    tool point, against MuJoCo's contact force (and its moment about the tool point), pressing on a
    table with a tilted tool carrying 0.6 kg, a sensor turned and shifted in the tool frame, and a C_z
    tool point that is not the description's tool."""
    tool = {"xyz": [0.01, 0.0, 0.12], "rpy": [0.0, 0.3, 0.0], "mass": 0.6, "com": [0, 0.01, -0.05],
            "inertia": [4e-4, 4e-4, 1e-4, 0, 0, 0]}  # fmt: skip
    sensors = {"wrist": {"pose": {"xyz": [0.0, 0.0, -0.03], "rpy": [0.2, -0.1, 0.7]}}}
    desc = RobotDescription.load({"description": "puma560", "tool": tool, "sensors": sensors})
    robot = Robot.from_description(desc)
    q0 = np.array([0.0, 0.3, -3.0, 0.0, -0.44, 0.0])
    T0 = robot.forward_kinematics(q0)
    table = [{"box": [0.4, 0.4, 0.05], "pose": {"xyz": [T0[0, 3], T0[1, 3], T0[2, 3] - 0.01 - 0.025]},
              "solref": [-10000, -150], "solimp": [0.9, 0.95, 0.001], "friction": 0.3}]  # fmt: skip
    arm = SimulatedArm(desc, PlantOptions(environment=parse_environment(table), gauge_noise_std=0.0), q0)
    push = np.array([3.0, -2.0, -25.0])  # pressing down and sideways (friction holds it)
    for _ in range(1500):
        q = arm.q.copy()
        arm.step(robot.gravity(q) + robot.jacobian(q)[:3].T @ push - 30.0 * arm.qd)
        arm.sense()
    assert arm.in_contact and arm.contact_force[2] < -20.0
    wrench_sensor = wrist_sensor(desc.sensors.wrist).wrench_from_gauges(arm.gauges)
    T_ee = transform_from_xyz_rpy([0.0, 0.005, 0.11], [0.0, 0.3, 0.05])  # C_z's own tool point
    kin = CzKinematics(robot, CoordinateSystem.for_robot(robot, "world", None, T_ee))
    kin.update(arm.q.copy(), np.zeros(6))
    at_point = ContactWrench(robot, T_ee).compute(wrench_sensor, kin.T_world[:3, :3], np.zeros(6))
    w = kin.wrench_in_cz(at_point, np.zeros(6))
    np.testing.assert_allclose(w[:3], arm.contact_force, atol=0.05)
    contact = arm.data.contact[0]
    r = np.asarray(contact.pos) - kin.T_world[:3, 3]  # from the tool point to where the tip touches
    np.testing.assert_allclose(w[3:], np.cross(r, arm.contact_force), atol=5e-4)


def test_the_tool_body_is_in_the_model_and_the_plant_alike() -> None:
    """The tool's mass: Pinocchio's gravity torques equal MuJoCo's bias forces at rest (1e-9 N m)."""
    tool = {"xyz": [0, 0, 0.1], "mass": 1.5, "com": [0.02, 0, -0.04], "inertia": [2e-3, 2e-3, 5e-4, 0, 0, 0]}
    desc = RobotDescription.load({"description": "puma560", "tool": tool})
    plain = Robot.load("puma560")
    robot = Robot.from_description(desc)
    q = np.array([0.3, 0.5, -2.5, 0.4, -0.6, 0.2])
    arm = SimulatedArm(desc, PlantOptions(), q)
    import mujoco

    mujoco.mj_forward(arm.model, arm.data)
    np.testing.assert_allclose(robot.gravity(q), arm.data.qfrc_bias, atol=1e-9)
    assert np.abs(robot.gravity(q) - plain.gravity(q)).max() > 0.5  # the tool weighs


# ---- the force task's phases and safety events ----------------------------------------------------------
def _task(**changes: Any) -> ForceTask:
    cfg = load_config(FORCE_CONFIG)
    force = {**cfg["td"]["force"], **changes}
    return ForceTask(ForceTaskParams.from_config(section_of(ForceConfig, force)), 1e-3)


def _step(task: ForceTask, f_n: float, z: float = 0.26, valid: bool = True, done: bool = True) -> HoldReason:
    T_meas = np.eye(4)
    T_meas[:3, 3] = (0.58, -0.15, z)
    T_d = T_meas.copy()
    wrench = np.zeros(6)
    wrench[:3] = task.p.direction * f_n
    return task.step(done, T_meas, wrench, valid, T_d, np.zeros(6), np.zeros(6))


def test_the_task_runs_through_its_phases() -> None:
    task = _task()
    assert _step(task, 0.0, done=False) == HoldReason.NONE and task.phase == ForcePhase.NONE
    for _ in range(200):
        assert _step(task, 0.0) == HoldReason.NONE
    assert task.phase == ForcePhase.APPROACH and not task.force_controlled
    _step(task, 5.0)
    assert task.phase == ForcePhase.APPROACH  # one sample is no contact
    _step(task, 5.0)
    assert task.phase == ForcePhase.PRESS and task.force_controlled
    seen = {task.phase}
    for _ in range(6000):  # the surface pushes back what the task asks for
        assert _step(task, float(task.p.direction @ task.f_d[:3])) == HoldReason.NONE
        seen.add(task.phase)
    assert seen == {ForcePhase.PRESS, ForcePhase.SLIDE, ForcePhase.RELEASE, ForcePhase.RETRACT, ForcePhase.DONE}


@pytest.mark.parametrize(
    ("what", "reason"),
    [
        ("no surface", HoldReason.NO_CONTACT),
        ("force gone", HoldReason.CONTACT_LOST),
        ("through the surface", HoldReason.CONTACT_LOST),
        ("beyond the limit", HoldReason.FORCE_LIMIT),
        ("wrist dropout", HoldReason.WRIST_FAULT),
    ],
)
def test_each_safety_event_aborts_the_task_and_latches(what: str, reason: HoldReason) -> None:
    task = _task()
    for _ in range(10):
        _step(task, 0.0)
    if what == "no surface":
        for _ in range(10_000):
            if _step(task, 0.0) != HoldReason.NONE:
                break
    else:
        _step(task, 5.0)
        _step(task, 5.0)
        for _ in range(300):
            _step(task, float(task.p.direction @ task.f_d[:3]))
        assert task.phase == ForcePhase.PRESS
        for _ in range(100):
            if what == "force gone":
                got = _step(task, 0.0)
            elif what == "through the surface":
                got = _step(task, 20.0, z=0.26 - 0.011)
            elif what == "beyond the limit":
                got = _step(task, 61.0)
            else:
                got = _step(task, 20.0, valid=False)
            if got != HoldReason.NONE:
                break
    assert task.phase == ForcePhase.ABORTED and task.hold_reason == reason
    assert _step(task, 20.0) == reason and not task.force_controlled  # latched


# ---- the summary's figures ---------------------------------------------------------------------------
def test_force_metrics_on_a_made_up_press() -> None:
    """Contact at sample 10, a 30 N peak, in the band from sample 40, release at 200."""
    params = ForceTaskParams.from_config(section_of(ForceConfig, load_config(FORCE_CONFIG)["td"]["force"]))
    n = 300
    phase = np.full(n, ForcePhase.PRESS, dtype=np.uint8)
    phase[:10] = ForcePhase.APPROACH
    phase[100:200] = ForcePhase.SLIDE
    phase[200:] = ForcePhase.RELEASE
    f = np.zeros(n)
    f[10:40] = np.linspace(30.0, 18.0, 30)
    f[40:200] = 20.0 + 0.5 * np.sin(np.arange(160))
    slide = np.full(n, 0.001)
    depth = np.where(f > 0, f / 1e5, 0.0)
    m = force_metrics(phase, f, f, slide, depth, params, 1000.0, int(ForcePhase.DONE))
    assert m["settle_s"] == pytest.approx(0.030, abs=1e-3)  # the linspace leaves the band at 21 N → 19 N
    assert m["overshoot_ratio"] == pytest.approx(1.5)
    assert m["rms_error_n"] == pytest.approx(float(np.sqrt(np.mean((f[40:200] - 20.0) ** 2))), rel=1e-4)
    assert m["motion_rms_error_m"] == pytest.approx(0.001)
    assert m["surface"]["stiffness_n_m"] == pytest.approx(1e5)
    assert m["completed"] is True


# ---- validation ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["operator.algorithm=teleoperation"], "operator.C_o"),  # C_o must be C_z (its tool point) there
        (["td.servo_algorithm=operational_space"], "td.force"),
        (["td.force.set_point_n=70"], "td.force.set_point_n"),
        (["td.force.direction=[0, 0, 0]"], "td.force.direction"),
        (["td.trajectory.space=joint", "td.trajectory.waypoints=[[0, 0.3, -3.0, 0, -0.44, 0]]"], "td.trajectory.space"),
        (["plant.environment=[{box: [1, 1]}]"], "plant.environment[0].box"),
        (["plant.environment=[{sphere: 0.1, colour: red}]"], "plant.environment[0].colour"),
    ],
)
def test_what_the_force_task_cannot_do_is_refused_naming_the_key(overrides: list[str], key: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(FORCE_CONFIG, overrides)
    assert err.value.key == key, str(err.value)


# ---- configs/puma_force.yaml end to end (lockstep, the real nodes in one process) ------------------------
def _run_force(
    overrides: list[str],
    fault_at_s: float | None = None,
    fault: tuple[int, int, float] = (FAULT_DROPOUT, 0, 0.0),
    requests: dict[int, tuple[str, str]] | None = None,
) -> tuple[dict[str, Any], np.ndarray, np.ndarray, list[tuple[int, int, str]]]:
    """puma_force stepped in one process: the force figures, hist.hw, hist.servo and the answers to
    ``requests`` (tick -> (key, value): a ``nasrem set`` sent before that tick) as (id, status, message).
    ``fault`` (kind, gauge or joint, value) starts at ``fault_at_s`` for 0.5 s."""
    cfg = with_start_configuration(load_config(FORCE_CONFIG, overrides))
    ticks = int(run_duration_s(cfg, None) * cfg["servo"]["rate_hz"])
    answers = []
    with InProcessNodeSet(cfg, "lockstep") as ns:
        hw, sv = ns.gds.ring_reader("hist.hw", start="oldest"), ns.gds.ring_reader("hist.servo", start="oldest")
        writer = ns.gds.writer("fault.sensor")
        cli = GlobalDataSystem.attach(ns.gds.name, ns.layout, "l2")
        ack = ns.gds.reader("td.ack")
        ack_value = ack.new_value()
        try:
            for k in range(ticks):
                if fault_at_s is not None and k == int(fault_at_s * 1000):
                    v = writer.value
                    v["fault_id"], v["kind"], v["joint"], v["value"] = 1, fault[0], fault[1], fault[2]
                    v["start_tick"], v["end_tick"] = k, k + 500
                    writer.publish(k)
                if requests and k in requests:
                    send_request(cli, *requests[k])
                ns.step(k)
                if requests and ack.read(ack_value).seq:
                    got = (int(ack_value["request_id"]), int(ack_value["status"]), bytes(ack_value["message"]).decode())
                    if not answers or answers[-1][0] != got[0]:
                        answers.append(got)
        finally:
            cli.close()
        h, s = hw.new_buffer(ticks + 8), sv.new_buffer(ticks + 8)
        h, s = h[: hw.read_new(h)[0]], s[: sv.read_new(s)[0]]
    rec = ForceRecorder(cfg, np.eye(3))
    rec.on_servo(s)
    rec.on_hw(h)
    return rec.summary(), h, s, answers


@pytest.fixture(scope="module")
def puma_force_run() -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    return _run_force([])[:3]


def test_puma_force_meets_its_bounds_against_mujocos_contact_force(puma_force_run: Any) -> None:
    force, _, s = puma_force_run
    assert force["completed"], force
    assert force["settle_s"] <= 0.3
    assert force["rms_error_n"] <= 1.0
    assert force["overshoot_ratio"] <= 1.3
    assert force["motion_rms_error_m"] <= 0.002
    assert force["surface"]["stiffness_n_m"] >= 1e4  # the table is stiff: 20 N sinks it 2 mm at most
    assert not (np.abs(s["tau_demand"]) > Robot.load("puma560").torque_limits).any()  # no saturated demand
    assert (s["mode"] == Mode.RUNNING).all()


def test_a_wrist_dropout_while_pressing_holds_the_arm() -> None:
    force, _, s, _ = _run_force(["duration_s=5"], fault_at_s=4.4)
    reasons = s["hold_reason"][s["mode"] == Mode.HOLD]
    assert reasons.size and (reasons == HoldReason.WRIST_FAULT).all()
    assert force["final_phase"] == "aborted"


def test_sliding_off_the_table_is_contact_lost_not_a_dive() -> None:
    """The table ends 4 cm along the slide: the force task holds the arm with contact_lost, and the tool
    sinks no more than the penetration bound past the surface."""
    table = (
        "[{name: table, box: [0.16, 0.4, 0.05], pose: {xyz: [0.54, -0.15, 0.225]}, solref: [-10000, -150], "
        "solimp: [0.9, 0.95, 0.001], friction: 0.2}]"
    )
    _, _, s, _ = _run_force([f"plant.environment={table}"])
    reasons = s["hold_reason"][s["mode"] == Mode.HOLD]
    assert reasons.size and reasons[0] == HoldReason.CONTACT_LOST
    lost = int(np.flatnonzero(s["mode"] == Mode.HOLD)[0])
    z_surface = 0.25 + 0.01  # the tool point on the table top
    assert s["x"][lost:, 2].min() > z_surface - 0.003 - 0.005  # the bound (3 mm), then the position hold stops it


def test_a_faulty_gauge_while_pressing_is_rejected_by_sp_and_holds_the_arm() -> None:
    """Gauge 3 reads 3 units off while the tool presses: SP's consistency comparator rejects the readings,
    the wrist goes stale and the force task holds the arm (wrist_fault)."""
    force, _, s, _ = _run_force(["duration_s=5"], fault_at_s=4.4, fault=(FAULT_GAUGE, 2, 3.0))
    reasons = s["hold_reason"][s["mode"] == Mode.HOLD]
    assert reasons.size and (reasons == HoldReason.WRIST_FAULT).all()
    assert force["final_phase"] == "aborted"


def test_the_gauge_comparator_passes_sound_readings_and_rejects_a_gauge_out_of_line() -> None:
    """The plant's readings of random loads (its own sensor model, manufacturing spread included) pass;
    one gauge off by a tenth of the readings' size does not."""
    from nasrem.hw.wrist_gauges import WristGauges
    from nasrem.sp.joint_processing import WristSensoryProcessing

    sheet = RobotDescription.load("puma560").sensors.wrist
    plant, sp = WristGauges(sheet), WristSensoryProcessing(wrist_sensor(sheet), 1)
    rng = np.random.default_rng(4)
    readings = np.zeros(8)
    for _ in range(200):
        load = np.concatenate([rng.normal(scale=30.0, size=3), rng.normal(scale=2.0, size=3)])
        plant.readings(load, out=readings)
        sp.process(readings)
        assert sp.valid
        np.testing.assert_allclose(sp.wrench, load, atol=1e-9)
        bad = readings.copy()
        bad[int(rng.integers(8))] += 0.5 * np.linalg.norm(readings) + 0.5
        sp.process(bad)
        assert not sp.valid
    assert sp.inconsistent == 200


def test_switching_away_from_hybrid_force_before_the_task_is_bumpless_and_refused_during_it(
    puma_force_run: Any,
) -> None:
    """A nasrem set to operational_space at 1 s (in the plan, before the force task) is applied, the
    torque stays continuous, and the force task never begins; the same switch while pressing is refused."""
    switch = {1000: ("td.servo_algorithm", "operational_space")}
    _, _, s, answers = _run_force(["duration_s=4.5"], requests=switch)
    assert answers and answers[0][1] == 0, answers  # Status.OK: applied
    assert (s["force_phase"] == ForcePhase.NONE).all() and (s["mode"] == Mode.RUNNING).all()
    step = np.abs(np.diff(s["tau"], axis=0)).max(axis=1)
    around = step[995:1100].max()
    assert around < 3.0 * step[500:990].max() + 0.05, (around, step[500:990].max())
    pressing = int(np.flatnonzero(puma_force_run[2]["force_phase"] == ForcePhase.PRESS)[0]) + 100
    switch = {pressing: ("td.servo_algorithm", "operational_space")}
    _, _, s, answers = _run_force([f"duration_s={(pressing + 200) / 1000}"], requests=switch)
    assert answers and answers[0][1] != 0 and "under way" in answers[0][2], answers
    assert s["force_phase"][-1] in (ForcePhase.PRESS, ForcePhase.SLIDE)


def test_a_short_hold_pauses_the_task_and_a_long_one_ends_it() -> None:
    """Holds for other reasons (a stale input, overload): up to td.force.max_pause_s the task pauses and
    goes on in the same phase; longer, it ends with that reason."""
    task = _task()
    for _ in range(10):
        _step(task, 0.0)
    _step(task, 5.0)
    _step(task, 5.0)
    assert task.phase == ForcePhase.PRESS
    t = task.t_phase
    for _ in range(10):  # 10 ms of holds
        task.held(HoldReason.STALE_KINEMATICS)
    assert task.phase == ForcePhase.PRESS and task.t_phase == t
    assert _step(task, float(task.p.direction @ task.f_d[:3])) == HoldReason.NONE
    for _ in range(25):  # 25 ms > 20 ms
        task.held(HoldReason.OVERLOAD)
    assert task.phase == ForcePhase.ABORTED and task.hold_reason == HoldReason.OVERLOAD


def test_force_metrics_skip_the_ticks_without_a_sample() -> None:
    """A real-time arm that was late skips tick numbers: those ticks carry no force (NaN), not zero."""
    params = ForceTaskParams.from_config(section_of(ForceConfig, load_config(FORCE_CONFIG)["td"]["force"]))
    phase = np.full(200, ForcePhase.PRESS, dtype=np.uint8)
    phase[150:] = ForcePhase.RELEASE
    f = np.full(200, 20.0)
    f[:5] = 0.0
    f[5:10] = 26.0
    f[100:103] = np.nan
    m = force_metrics(phase, f, f, np.zeros(200), np.full(200, 2e-4), params, 1000.0, int(ForcePhase.DONE))
    assert m["settle_s"] == pytest.approx(0.005) and m["rms_error_n"] == 0.0
