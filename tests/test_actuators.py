"""Tests of nasrem.wm.actuators: the actuator-to-joint maps, power conservation, coupled wrists and the
encoder quantisation.

Tolerance: TOL = 1e-12 relative to the size of the quantities (gear ratios up to ~100).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nasrem.errors import ConfigError
from nasrem.wm.actuators import ActuatorTransmission

TOL = 1e-12
# PUMA 560 gear ratios (robot-parameters.md, Corke & Armstrong-Helouvry 1994).
PUMA_G = np.array([-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686])


def puma_style_coupling(c65: float = -1.0) -> np.ndarray:
    """Lower-triangular wrist coupling: joint 6 turns when motor 5 turns (Stäubli RX / PUMA family)."""
    C = np.eye(6)
    C[5, 4] = c65
    return C


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(560)


@pytest.fixture(params=["uncoupled", "puma_wrist", "random"])
def transmission(request: pytest.FixtureRequest, rng: np.random.Generator) -> ActuatorTransmission:
    if request.param == "uncoupled":
        return ActuatorTransmission(PUMA_G)
    if request.param == "puma_wrist":
        return ActuatorTransmission(PUMA_G, puma_style_coupling())
    return ActuatorTransmission(PUMA_G, np.eye(6) + 0.3 * rng.normal(size=(6, 6)))


def test_definition_k_is_c_times_inverse_gear(transmission: ActuatorTransmission) -> None:
    K = transmission.coupling @ np.diag(1.0 / transmission.gear_ratios)
    np.testing.assert_allclose(transmission.matrix, K, rtol=0, atol=TOL)
    np.testing.assert_allclose(transmission.matrix @ transmission.inverse_matrix, np.eye(6), atol=1e-10)


def test_uncoupled_joint_is_motor_over_gear(rng: np.random.Generator) -> None:
    tr = ActuatorTransmission(PUMA_G)
    theta_m = rng.uniform(-500.0, 500.0, size=6)
    np.testing.assert_allclose(tr.motor_to_joint_position(theta_m), theta_m / PUMA_G, rtol=TOL)
    np.testing.assert_allclose(tr.joint_to_motor_torque(np.ones(6)), 1.0 / PUMA_G, rtol=TOL)  # τ_m = τ / G


def test_round_trips(transmission: ActuatorTransmission, rng: np.random.Generator) -> None:
    for _ in range(20):
        x = rng.uniform(-3.0, 3.0, size=6)
        for to_motor, to_joint in (
            (transmission.joint_to_motor_position, transmission.motor_to_joint_position),
            (transmission.joint_to_motor_velocity, transmission.motor_to_joint_velocity),
            (transmission.joint_to_motor_torque, transmission.motor_to_joint_torque),
        ):
            np.testing.assert_allclose(to_joint(to_motor(x)), x, atol=1e-11)


def test_power_is_conserved(transmission: ActuatorTransmission, rng: np.random.Generator) -> None:
    for _ in range(20):
        dtheta_m = rng.uniform(-300.0, 300.0, size=6)  # [rad/s] motor side
        tau_m = rng.uniform(-0.5, 0.5, size=6)  # [N m] motor side
        dtheta = transmission.motor_to_joint_velocity(dtheta_m)
        tau = transmission.motor_to_joint_torque(tau_m)
        p_motor, p_joint = tau_m @ dtheta_m, tau @ dtheta
        assert abs(p_motor - p_joint) <= TOL * max(1.0, float(np.abs(tau_m) @ np.abs(dtheta_m)))
        # And from the joint side.
        tau_j = rng.uniform(-50.0, 50.0, size=6)
        assert abs(transmission.joint_to_motor_torque(tau_j) @ dtheta_m - tau_j @ dtheta) <= 1e-10


def test_puma_style_wrist_coupling() -> None:
    """Turning motor 5 alone moves joints 5 and 6; holding joint 6 needs motor 6 to compensate."""
    tr = ActuatorTransmission(PUMA_G, puma_style_coupling(-1.0))
    theta_m = np.zeros(6)
    theta_m[4] = 2 * math.pi * PUMA_G[4]  # one turn of joint 5's gear output
    theta = tr.motor_to_joint_position(theta_m)
    np.testing.assert_allclose(theta, [0, 0, 0, 0, 2 * math.pi, -2 * math.pi], atol=TOL)
    theta_m = tr.joint_to_motor_position([0, 0, 0, 0, 1.0, 0.0])
    np.testing.assert_allclose(theta_m, [0, 0, 0, 0, PUMA_G[4], PUMA_G[5]], rtol=TOL)
    # A torque on joint 6 alone loads both wrist motors: τ_m = Kᵀ τ.
    tau_m = tr.joint_to_motor_torque([0, 0, 0, 0, 0, 1.0])
    np.testing.assert_allclose(tau_m, [0, 0, 0, 0, -1.0 / PUMA_G[4], 1.0 / PUMA_G[5]], rtol=TOL)


def test_differential_wrist() -> None:
    """Two motors through a bevel differential: pitch = mean, roll = half difference of the outputs."""
    G = np.array([50.0, 50.0])
    tr = ActuatorTransmission(G, [[0.5, 0.5], [0.5, -0.5]])
    np.testing.assert_allclose(tr.motor_to_joint_position([50.0, 50.0]), [1.0, 0.0], atol=TOL)
    np.testing.assert_allclose(tr.motor_to_joint_position([50.0, -50.0]), [0.0, 1.0], atol=TOL)
    # Both motors share a pitch torque; a roll torque needs opposite motor torques.
    np.testing.assert_allclose(tr.joint_to_motor_torque([2.0, 0.0]), [0.02, 0.02], atol=TOL)
    np.testing.assert_allclose(tr.joint_to_motor_torque([0.0, 2.0]), [0.02, -0.02], atol=TOL)


def test_out_parameters_write_in_place(transmission: ActuatorTransmission) -> None:
    buf = np.empty(6)
    for fn in (
        transmission.motor_to_joint_position,
        transmission.joint_to_motor_position,
        transmission.motor_to_joint_velocity,
        transmission.joint_to_motor_velocity,
        transmission.motor_to_joint_torque,
        transmission.joint_to_motor_torque,
    ):
        assert fn(np.ones(6), out=buf) is buf
        np.testing.assert_array_equal(buf, fn(np.ones(6)))
    counts = np.empty(6, dtype=np.int64)
    assert transmission.joint_to_counts(np.ones(6), 4096, out=counts) is counts
    assert transmission.counts_to_joint(counts, 4096, out=buf) is buf


@pytest.mark.parametrize("cpr", [4096, np.array([2000.0, 4096, 8192, 1000, 1000, 500])])
def test_encoder_quantisation_within_half_a_count(
    transmission: ActuatorTransmission, cpr: float | np.ndarray, rng: np.random.Generator
) -> None:
    half_count_motor = math.pi / np.asarray(cpr, dtype=float)  # [rad] at the motor
    bound_joint = np.abs(transmission.matrix) @ (half_count_motor * np.ones(6))
    for _ in range(200):
        theta = rng.uniform(-3.0, 3.0, size=6)
        counts = transmission.joint_to_counts(theta, cpr)
        assert counts.dtype == np.int64
        measured = transmission.counts_to_joint(counts, cpr)
        motor_err = transmission.joint_to_motor_position(theta) - transmission.joint_to_motor_position(measured)
        assert np.all(np.abs(motor_err) <= half_count_motor * (1 + 1e-9))
        assert np.all(np.abs(measured - theta) <= bound_joint * (1 + 1e-9))
    # Exact counts survive the round trip.
    counts = rng.integers(-(10**6), 10**6, size=6)
    np.testing.assert_array_equal(transmission.joint_to_counts(transmission.counts_to_joint(counts, cpr), cpr), counts)


def test_encoder_counts_of_one_joint_turn_uncoupled() -> None:
    tr = ActuatorTransmission([100.0, -50.0])
    counts = tr.joint_to_counts([2 * math.pi, 2 * math.pi], 1000)
    np.testing.assert_array_equal(counts, [100_000, -50_000])


@pytest.mark.parametrize(
    ("gears", "coupling", "key"),
    [
        ([], None, "gear_ratios"),
        ([[1.0, 2.0]], None, "gear_ratios"),
        ([1.0, 0.0], None, "gear_ratios"),
        ([1.0, math.inf], None, "gear_ratios"),
        ([1.0, 2.0], np.eye(3), "coupling"),
        ([1.0, 2.0], [[1.0, 2.0], [2.0, 4.0]], "coupling"),
        ([1.0, 2.0], [[1.0, math.nan], [0.0, 1.0]], "coupling"),
    ],
)
def test_validation_names_the_key(gears: object, coupling: object, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        ActuatorTransmission(gears, coupling)  # type: ignore[arg-type]
    assert err.value.key == key
