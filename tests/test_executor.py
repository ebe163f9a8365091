"""The Servo executor (§2.4.3, §4.3): each algorithm's law on hand-made inputs, the safe hold, torque limits."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from nasrem.config.sections import GainsConfig, section_of
from nasrem.config.validation import validate_section
from nasrem.interfaces.vocabulary import ALGORITHM_IDS, ALGORITHM_NAMES, POSITION_HOLDS, HoldReason, Mode
from nasrem.td.executor import ServoExecutor, ServoInputs

N = 3
DT = 0.001
GAINS = {
    "kp": [400.0, 300.0, 200.0],
    "kv": [40.0, 35.0, 30.0],
    "kp_cartesian": [100.0, 110.0, 120.0, 50.0, 60.0, 70.0],
    "kv_cartesian": [20.0, 21.0, 22.0, 10.0, 11.0, 12.0],
    "k_posture": 16.0,
    "pd_kp": [1000.0, 800.0, 600.0],
    "pd_kv": [50.0, 40.0, 30.0],
}
TYPED_GAINS: GainsConfig = section_of(GainsConfig, validate_section("td", {"gains": GAINS})["gains"])
LIMITS = np.array([100.0, 80.0, 60.0])
HOLD_KV = np.array([20.0, 15.0, 10.0])
POSTURE = np.array([0.1, -0.2, 0.3])


def executor(algorithm: str) -> ServoExecutor:
    return ServoExecutor(N, algorithm, TYPED_GAINS, LIMITS, HOLD_KV, POSTURE, DT)


@pytest.fixture
def x() -> ServoInputs:
    """Inputs with every term distinct and nonzero, so each law's use of them shows."""
    rng = np.random.default_rng(7)
    x = ServoInputs(N)
    x.q[:] = [0.2, -0.1, 0.4]
    x.qd[:] = [0.3, -0.2, 0.1]
    x.q_d[:] = [0.21, -0.12, 0.405]
    x.qd_d[:] = [0.35, -0.15, 0.12]
    x.qdd_d[:] = [1.0, -0.5, 0.25]
    M = rng.normal(size=(N, N))
    x.A[:] = M @ M.T + N * np.eye(N)
    x.C[:] = rng.normal(size=(N, N))
    x.g[:] = [0.0, 12.0, -3.0]
    x.friction[:] = [-0.4, 0.3, -0.1]
    x.tau_model[:] = [1.5, 14.0, -2.0]
    x.J[:] = rng.normal(size=(6, N))
    x.J_inv[:] = np.linalg.pinv(x.J)
    L = rng.normal(size=(6, 6))
    x.Lambda[:] = L @ L.T + np.eye(6)
    x.mu[:] = rng.normal(size=6)
    x.p[:] = rng.normal(size=6)
    x.N_T[:] = rng.normal(size=(N, N)) * 0.1
    x.T[:3, :3] = pin.exp3(np.array([0.1, -0.2, 0.05]))
    x.T[:3, 3] = [0.5, 0.1, 0.4]
    x.T_d[:3, :3] = pin.exp3(np.array([0.11, -0.19, 0.06]))
    x.T_d[:3, 3] = [0.51, 0.09, 0.41]
    x.xd_d[:] = [0.1, 0.0, -0.1, 0.05, 0.0, 0.02]
    x.xdd_d[:] = [0.5, -0.2, 0.1, 0.0, 0.3, 0.0]
    return x


def pose_error(x: ServoInputs) -> np.ndarray:
    return np.concatenate([x.T_d[:3, 3] - x.T[:3, 3], pin.log3(x.T_d[:3, :3] @ x.T[:3, :3].T)])


def run(alg: str, x: ServoInputs) -> tuple[ServoExecutor, np.ndarray]:
    """The executor after one cycle and its torque demand (before the limits)."""
    ex = executor(alg)
    tau = ex.compute(x, HoldReason.NONE)
    assert ex.mode == Mode.RUNNING and ex.hold_reason == HoldReason.NONE
    assert np.array_equal(tau, np.clip(ex.tau_demand, -LIMITS, LIMITS))
    return ex, ex.tau_demand.copy()


# ---- the laws -------------------------------------------------------------------------------------
def test_pd(x):
    e, ed = x.q_d - x.q, x.qd_d - x.qd
    _, tau = run("pd", x)
    assert np.allclose(tau, np.multiply(GAINS["pd_kp"], e) + np.multiply(GAINS["pd_kv"], ed))


def test_pd_gravity(x):
    e, ed = x.q_d - x.q, x.qd_d - x.qd
    _, tau = run("pd_gravity", x)
    assert np.allclose(tau, np.multiply(GAINS["pd_kp"], e) + np.multiply(GAINS["pd_kv"], ed) + x.g)


def test_computed_torque(x):
    """τ = A (θ̈_d + Kp e + Kv ė) + C θ̇ + g - friction, with this cycle's θ̇ in C θ̇."""
    e, ed = x.q_d - x.q, x.qd_d - x.qd
    v = x.qdd_d + np.multiply(GAINS["kp"], e) + np.multiply(GAINS["kv"], ed)
    _, tau = run("computed_torque", x)
    assert np.allclose(tau, x.A @ v + x.C @ x.qd + x.g - x.friction)


def test_computed_torque_makes_the_error_dynamics_linear(x):
    """On an exact model the closed loop is ë + Kv ė + Kp e = 0: the acceleration the law asks of the
    model is θ̈_d + Kp e + Kv ė."""
    _, tau = run("computed_torque", x)
    qdd = np.linalg.solve(x.A, tau - x.C @ x.qd - x.g + x.friction)
    e, ed = x.q_d - x.q, x.qd_d - x.qd
    assert np.allclose(x.qdd_d - qdd + np.multiply(GAINS["kv"], ed) + np.multiply(GAINS["kp"], e), 0.0)


def test_feedforward(x):
    e, ed = x.q_d - x.q, x.qd_d - x.qd
    _, tau = run("feedforward", x)
    assert np.allclose(tau, x.tau_model + np.multiply(GAINS["pd_kp"], e) + np.multiply(GAINS["pd_kv"], ed))


def test_operational_space(x):
    """τ = Jᵀ (Λ (ẍ_d + Kp e_x + Kv ė_x) + μ + p) + Nᵀ A (k (θ_rest - θ) - 2√k θ̇) - friction."""
    e_x = pose_error(x)
    ed_x = x.xd_d - x.J @ x.qd
    F = x.Lambda @ (x.xdd_d + np.multiply(GAINS["kp_cartesian"], e_x) + np.multiply(GAINS["kv_cartesian"], ed_x))
    k = GAINS["k_posture"]
    tau_posture = x.A @ (k * (POSTURE - x.q) - 2 * np.sqrt(k) * x.qd)
    ex, tau = run("operational_space", x)
    assert np.allclose(ex.e_x, e_x)
    assert np.allclose(tau, x.J.T @ (F + x.mu + x.p) + x.N_T @ tau_posture - x.friction)


def test_resolved_rate_integrates_the_commanded_joint_rate(x):
    """θ̇_cmd = J_inv (ẋ_d + Kp e_x), θ_cmd += θ̇_cmd dt from the measured θ, tracked by PD + g."""
    ex = executor("resolved_rate")
    qd_cmd = x.J_inv @ (x.xd_d + np.multiply(GAINS["kp_cartesian"], pose_error(x)))
    q_cmd = x.q + qd_cmd * DT
    tau = ex.compute(x, HoldReason.NONE)
    expect = np.multiply(GAINS["pd_kp"], q_cmd - x.q) + np.multiply(GAINS["pd_kv"], qd_cmd - x.qd) + x.g
    assert np.allclose(tau, expect)
    ex.compute(x, HoldReason.NONE)  # the command keeps integrating from where it was
    assert np.allclose(ex.q_cmd, x.q + 2 * qd_cmd * DT)


def test_avoidance_torque_is_added(x):
    _, tau = run("pd_gravity", x)
    x.tau_avd[:] = [1.0, -2.0, 0.5]
    _, tau_avd = run("pd_gravity", x)
    assert np.allclose(tau_avd - tau, x.tau_avd)


def test_every_algorithm_has_an_id():
    names = {"pd", "pd_gravity", "computed_torque", "feedforward", "operational_space", "resolved_rate", "hybrid_force"}
    assert set(ALGORITHM_IDS) == names
    assert all(ALGORITHM_NAMES[i] == a for a, i in ALGORITHM_IDS.items())
    with pytest.raises(ValueError, match="unknown servo algorithm 'magic'; one of pd, pd_gravity"):
        executor("magic")


# ---- the safe hold ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("alg", "reason"),
    # (hybrid_force holds its pose after a lost or missing contact instead: tests/test_force.py)
    [
        (a, r)
        for a in ALGORITHM_IDS
        for r in HoldReason
        if r != HoldReason.NONE and not (a == "hybrid_force" and r in POSITION_HOLDS)
    ],
)
def test_hold_is_gravity_minus_damping_and_says_why(x, alg, reason):
    ex = executor(alg)
    tau = ex.compute(x, reason)
    assert ex.mode == Mode.HOLD and ex.hold_reason == reason
    assert np.allclose(tau, x.g - HOLD_KV * x.qd)


def test_hold_then_resume(x):
    ex = executor("resolved_rate")
    ex.compute(x, HoldReason.NONE)
    assert ex.q_cmd_initialised
    ex.compute(x, HoldReason.STALE_DYNAMICS)
    assert ex.mode == Mode.HOLD and not ex.q_cmd_initialised  # the rate command restarts from θ
    x.q[:] += 0.05
    ex.compute(x, HoldReason.NONE)
    assert ex.mode == Mode.RUNNING and ex.hold_reason == HoldReason.NONE
    assert np.allclose(ex.q_cmd - ex.qd_cmd * DT, x.q)


def test_hold_adds_avoidance_torque_too(x):
    x.tau_avd[:] = [0.5, 0.5, -0.5]
    tau = executor("computed_torque").compute(x, HoldReason.SENSOR_FAULT)
    assert np.allclose(tau, x.g - HOLD_KV * x.qd + x.tau_avd)


# ---- torque limits ---------------------------------------------------------------------------------
def test_demands_beyond_the_limits_are_clipped_and_counted(x):
    ex = executor("pd")
    x.q_d[:] = x.q + np.array([1.0, -1.0, 0.01])  # 1000 and 800 N m asked of joints 1 and 2
    tau = ex.compute(x, HoldReason.NONE)
    assert tau[0] == LIMITS[0] and tau[1] == -LIMITS[1]
    assert abs(tau[2]) < LIMITS[2] and tau[2] == ex.tau_demand[2]
    assert ex.tau_demand[0] > LIMITS[0]  # the demand is kept for the record
    assert ex.saturation_cycles == 1
    ex.compute(x, HoldReason.NONE)
    assert ex.saturation_cycles == 2
    x.q_d[:] = x.q
    ex.compute(x, HoldReason.NONE)
    assert ex.saturation_cycles == 2


def test_a_hold_is_clipped_too(x):
    ex = executor("pd")
    x.qd[:] = [10.0, 0.0, 0.0]  # g - Kv θ̇ = -200 N m on joint 1
    tau = ex.compute(x, HoldReason.SENSOR_FAULT)
    assert tau[0] == -LIMITS[0] and ex.saturation_cycles == 1


def test_compute_writes_into_preallocated_arrays(x):
    ex = executor("computed_torque")
    ids = (id(ex.tau), id(ex.tau_demand))
    out = ex.compute(x, HoldReason.NONE)
    assert out is ex.tau and (id(ex.tau), id(ex.tau_demand)) == ids
