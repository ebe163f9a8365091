"""The simulated arm (MuJoCo standing in for the hardware): torque limits, sensors, plant perturbations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import nasrem
from nasrem.description.robot_description import RobotDescription
from nasrem.hw.sim_arm import (
    N_GAUGES,
    SENSOR_JOINT_POSITION,
    SENSOR_JOINT_TORQUE,
    SENSOR_JOINT_VELOCITY,
    SENSOR_WRIST_GAUGE,
    PlantOptions,
    SimulatedArm,
    decode_sensor_id,
)
from nasrem.wm.actuators import ActuatorTransmission
from nasrem.wm.wrist_sensor import wrist_sensor

Q = np.array([0.3, -0.4, 0.6, 0.2, 0.7, -0.3])  # away from the joint limits
QD = np.array([1.0, 0.8, -0.9, 1.2, -1.1, 1.3])  # fast enough for the dry friction to slide
G = 9.81


@pytest.fixture(scope="module")
def desc():
    return RobotDescription.load("puma560")


@pytest.fixture(scope="module")
def robot():
    return nasrem.load_robot("puma560")


def hold_torque(arm: SimulatedArm) -> np.ndarray:
    """MuJoCo's own bias force at the current state: the torque that holds the arm still."""
    return arm.data.qfrc_bias.copy()


# ---- torque limits ----------------------------------------------------------------------------------
def test_torques_beyond_the_limits_are_clipped_and_counted(desc):
    arm = SimulatedArm(desc, PlantOptions(), Q)
    limits = arm.torque_limits
    cmd = np.array([2.0, -2.0, 0.5, 1.5, -0.2, 0.0]) * limits
    arm.step(cmd)
    assert np.allclose(arm.tau_applied, np.clip(cmd, -limits, limits))
    assert arm.saturated.tolist() == [True, True, False, True, False, False]
    assert arm.saturation_count == 1
    assert np.allclose(arm.data.actuator_force, arm.tau_applied)  # what MuJoCo applied
    arm.step(cmd)
    assert arm.saturation_count == 2
    arm.step(0.5 * limits)
    assert arm.saturation_count == 2 and not arm.saturated.any()


def test_a_non_finite_command_is_never_integrated(desc):
    arm = SimulatedArm(desc, PlantOptions(), Q)
    cmd = hold_torque(arm)
    cmd[2] = np.nan
    arm.step(cmd)
    assert np.all(arm.tau_applied == 0.0)
    assert np.all(np.isfinite(arm.q)) and np.all(np.isfinite(arm.qd))


# ---- sensors ---------------------------------------------------------------------------------------
def test_encoder_counts_are_within_half_a_count_of_the_true_angle(desc):
    arm = SimulatedArm(desc, PlantOptions(encoder_counts_per_rev=4096))
    res = arm.joint_resolution()
    rng = np.random.default_rng(0)
    lo, hi = desc.position_limits()
    q_read = np.zeros(arm.dof)
    # The world model's transmission reads the plant's counts back (the plant has its own encoder model).
    transmission = ActuatorTransmission([lk.motor.gear_ratio for lk in desc.links])
    for _ in range(50):
        q = rng.uniform(lo, hi)
        arm.reset(q)
        arm.sense()
        assert arm.counts.dtype == np.int64
        transmission.counts_to_joint(arm.counts, 4096.0, out=q_read)
        assert np.all(np.abs(q_read - q) <= 0.5 * res * (1 + 1e-9))
    # The resolution is 2π / (cpr · |G|) at the joint: the PUMA's gears make it fine.
    gears = np.array([lk.motor.gear_ratio for lk in desc.links])
    assert np.allclose(res, 2 * np.pi / (4096 * np.abs(gears)))


def test_sensor_noise_is_seeded_and_has_the_configured_spread(desc):
    opts = PlantOptions(velocity_noise_std=0.01, torque_noise_std=0.1, gauge_noise_std=0.002, seed=3)
    a, b = SimulatedArm(desc, opts, Q), SimulatedArm(desc, opts, Q)
    samples = []
    for _ in range(400):
        a.sense()
        b.sense()
        assert np.array_equal(a.qd_meas, b.qd_meas) and np.array_equal(a.gauges, b.gauges)
        samples.append(a.qd_meas - a.qd)
    assert np.std(samples) == pytest.approx(0.01, rel=0.1)
    c = SimulatedArm(desc, PlantOptions(velocity_noise_std=0.01, seed=4), Q)
    c.sense()
    assert not np.array_equal(c.qd_meas, a.qd_meas)


def test_sensor_ids_carry_type_manipulator_and_joint(desc):
    arm = SimulatedArm(desc, PlantOptions(manipulator=2))
    n = arm.dof
    decoded = [decode_sensor_id(int(s)) for s in arm.sensor_ids]
    assert decoded[:n] == [(SENSOR_JOINT_POSITION, 2, j + 1) for j in range(n)]
    assert decoded[n : 2 * n] == [(SENSOR_JOINT_VELOCITY, 2, j + 1) for j in range(n)]
    assert decoded[2 * n : 3 * n] == [(SENSOR_JOINT_TORQUE, 2, j + 1) for j in range(n)]
    assert decoded[3 * n :] == [(SENSOR_WRIST_GAUGE, 2, k + 1) for k in range(N_GAUGES)]
    assert len(set(arm.sensor_ids.tolist())) == len(arm.sensor_ids)


# ---- plant perturbations -----------------------------------------------------------------------------
@pytest.mark.parametrize("mass", [0.0, 2.0, 5.0])
def test_a_payload_shows_in_the_wrist_force_as_m_g(desc, robot, mass):
    arm = SimulatedArm(desc, PlantOptions(payload_mass_kg=mass, payload_com_m=(0.0, 0.0, 0.05)), Q)
    arm.step(hold_torque(arm))  # held still: the wrist carries the payload's weight only
    arm.sense()
    assert np.abs(arm.qd).max() < 1e-9
    f_tool = arm.wrench_true[:3]
    assert np.linalg.norm(f_tool) == pytest.approx(mass * G, abs=1e-9)
    R_world_tool = robot.forward_kinematics(arm.q.copy())[:3, :3]
    assert np.allclose(R_world_tool @ f_tool, [0.0, 0.0, mass * G], atol=1e-9)  # vertical support force
    # The moment is that of the weight about the sensor: r × f with r the payload's centre of mass.
    assert np.allclose(arm.wrench_true[3:], np.cross([0.0, 0.0, 0.05], f_tool), atol=1e-9)
    # The strain gauges carry the same wrench (F = R_w W with the data sheet's calibration).
    wrist = wrist_sensor(desc.sensors.wrist)
    assert np.allclose(wrist.wrench_from_gauges(arm.gauges), arm.wrench_true, atol=1e-9)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_plants_friction_is_the_descriptions_in_both_directions(desc, robot, direction):
    """Viscous + Coulomb with the asymmetric T_c+ / T_c- of the description, whichever way each joint moves
    (MuJoCo's symmetric frictionloss plus the arm's constant remainder): the world model's friction."""
    arm = SimulatedArm(desc, PlantOptions(), Q)
    qd = direction * QD
    arm.reset(Q, qd)
    arm.step(np.zeros(arm.dof))
    d = arm.data
    plant_friction = d.qfrc_constraint + d.qfrc_passive + d.qfrc_applied  # of the step just taken
    assert np.allclose(plant_friction, robot.friction(qd), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("scale", [0.0, 0.5, 2.0])
def test_friction_scale_scales_every_friction_term(desc, robot, scale):
    arm = SimulatedArm(desc, PlantOptions(friction_scale=scale), Q)
    ref = SimulatedArm(desc, PlantOptions(), Q)
    assert np.allclose(arm.model.dof_damping, scale * ref.model.dof_damping)
    assert np.allclose(arm.model.dof_frictionloss, scale * ref.model.dof_frictionloss)
    arm.reset(Q, QD)
    arm.step(np.zeros(arm.dof))
    d = arm.data
    assert np.allclose(d.qfrc_constraint + d.qfrc_passive + d.qfrc_applied, scale * robot.friction(QD), atol=1e-9)


def test_options_from_a_config():
    from nasrem.config import load_config
    from nasrem.config.sections import run_sections

    overrides = ["plant.payload_mass_kg=1.5", "plant.friction_scale=1.2", "servo.rate_hz=500"]
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "puma.yaml", overrides)
    sections = run_sections(cfg)
    opts = PlantOptions.from_config(sections.servo, sections.plant)
    assert opts.timestep_s == pytest.approx(0.002)
    assert opts.payload_mass_kg == 1.5 and opts.friction_scale == 1.2
    assert opts.velocity_noise_std == cfg["plant"]["velocity_noise_std"]
