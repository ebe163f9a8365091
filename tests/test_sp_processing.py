"""Level-1 Sensory Processing (§2.1, §3): comparators, faults and recovery, the Kalman filter, the wrist."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from nasrem.sp.joint_processing import (
    REJECT_JUMP,
    REJECT_NAN,
    REJECT_RANGE,
    REJECT_VELOCITY,
    FilterParameters,
    JointSensoryProcessing,
    WristSensoryProcessing,
    steady_state_gains,
)
from nasrem.wm.actuators import ActuatorTransmission
from nasrem.wm.forces import StrainGaugeWrist, default_gauge_calibration

DT = 0.001
CPR = 65536.0
GEARS = [62.6, -107.8, 53.7]  # PUMA-like: fine joint-side resolution (1.5e-6 rad)
LOWER, UPPER = np.full(3, -2.0), np.full(3, 2.0)


def make_sp(**params) -> tuple[JointSensoryProcessing, ActuatorTransmission]:
    tr = ActuatorTransmission(GEARS)
    return JointSensoryProcessing(DT, tr, CPR, LOWER, UPPER, FilterParameters(**params)), tr


def feed(sp: JointSensoryProcessing, tr: ActuatorTransmission, q, qd, tau=None) -> None:
    counts = tr.joint_to_counts(np.asarray(q, dtype=float), CPR)
    sp.process(counts, np.asarray(qd, dtype=float), np.zeros(3) if tau is None else np.asarray(tau, float))


def settle(sp, tr, q, qd=(0.0, 0.0, 0.0), cycles=50) -> None:
    for _ in range(cycles):
        feed(sp, tr, q, qd)


def counts_with_nan_position(tr, q):
    """Counts are integers: a NaN position arrives as a NaN joint reading, so feed SP the raw path."""
    return tr.joint_to_counts(np.asarray(q, dtype=float), CPR).astype(float)


# ---- comparators ----------------------------------------------------------------------------------
def test_good_readings_pass_as_valid():
    sp, tr = make_sp()
    settle(sp, tr, [0.1, -0.2, 0.3])
    assert sp.valid.all() and not sp.reject_flags.any() and not sp.fault
    assert np.allclose(sp.q, [0.1, -0.2, 0.3], atol=1e-5)


@pytest.mark.parametrize("which", ["position", "velocity"])
def test_a_nan_reading_is_flagged_and_the_prediction_stands_in(which):
    sp, tr = make_sp()
    q0 = np.array([0.1, -0.2, 0.3])
    settle(sp, tr, q0, (0.5, 0.0, 0.0))  # joint 1 moving at 0.5 rad/s
    q_prev, qd_prev = sp.q.copy(), sp.qd.copy()
    counts = counts_with_nan_position(tr, q0 + np.array([0.5 * DT, 0.0, 0.0]))
    qd = np.array([0.5, 0.0, 0.0])
    if which == "position":
        counts[0] = np.nan
    else:
        qd[0] = np.nan
    sp.process(counts, qd, np.zeros(3))
    assert sp.reject_flags[0] & REJECT_NAN and not sp.valid[0]
    assert sp.valid[1:].all()  # one joint's bad reading does not taint the others
    assert np.all(np.isfinite(sp.q)) and np.all(np.isfinite(sp.qd))
    assert sp.q[0] == pytest.approx(q_prev[0] + qd_prev[0] * DT, abs=1e-15)  # the prediction
    assert sp.qd[0] == qd_prev[0]


def test_a_dead_encoder_channel_taints_only_the_joints_its_motor_drives():
    coupling = np.eye(3)
    coupling[2, 1] = 0.5  # joint 3 turns with motor 2 (a coupled wrist)
    tr = ActuatorTransmission(GEARS, coupling)
    sp = JointSensoryProcessing(DT, tr, CPR, LOWER, UPPER, FilterParameters())
    q0 = np.array([0.1, 0.2, 0.3])
    for _ in range(20):
        sp.process(tr.joint_to_counts(q0, CPR), np.zeros(3), np.zeros(3))
    counts = counts_with_nan_position(tr, q0)
    counts[1] = np.nan
    sp.process(counts, np.zeros(3), np.zeros(3))
    assert sp.valid.tolist() == [True, False, False]
    counts = counts_with_nan_position(tr, q0)
    counts[0] = np.nan
    sp.process(counts, np.zeros(3), np.zeros(3))
    assert sp.valid.tolist() == [False, True, True]
    assert np.allclose(sp.q, q0, atol=1e-5)


def test_a_reading_beyond_the_limits_is_rejected():
    sp, tr = make_sp(limit_margin_rad=0.1)
    settle(sp, tr, [1.98, 0.0, 0.0])
    feed(sp, tr, [2.11, 0.0, 0.0], [0.0, 0.0, 0.0])  # 0.11 past the limit, 0.13 from the prediction
    assert sp.reject_flags[0] & REJECT_RANGE and not sp.valid[0]
    assert sp.q[0] == pytest.approx(1.98, abs=1e-5)
    sp2, tr2 = make_sp(limit_margin_rad=0.1, max_jump_rad=0.5)
    settle(sp2, tr2, [2.05, 0.0, 0.0])  # inside the margin: believed
    feed(sp2, tr2, [2.15, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert sp2.reject_flags[0] == REJECT_RANGE  # out of range only, not a jump


def test_a_jump_from_the_prediction_is_rejected():
    sp, tr = make_sp(max_jump_rad=0.05)
    settle(sp, tr, [0.0, 0.5, 0.0])
    feed(sp, tr, [0.0, 0.56, 0.0], [0.0, 0.0, 0.0])
    assert sp.reject_flags.tolist() == [0, REJECT_JUMP, 0]
    assert sp.q[1] == pytest.approx(0.5, abs=1e-5)
    feed(sp, tr, [0.0, 0.54, 0.0], [0.0, 0.0, 0.0])  # 0.04: believable
    assert sp.valid.all()


def test_a_reading_faster_than_the_velocity_limit_is_rejected():
    sp, tr = make_sp(max_velocity_rad_s=20.0)
    settle(sp, tr, [0.0, 0.0, 0.0])
    feed(sp, tr, [0.0, 0.0, 0.0], [0.0, 0.0, -25.0])
    assert sp.reject_flags[2] == REJECT_VELOCITY and not sp.valid[2]
    assert abs(sp.qd[2]) < 1e-3  # the spike is not passed on


def test_non_finite_torque_readings_keep_the_last_good_value():
    sp, tr = make_sp()
    feed(sp, tr, [0, 0, 0], [0, 0, 0], [1.0, 2.0, 3.0])
    feed(sp, tr, [0, 0, 0], [0, 0, 0], [np.nan, 5.0, np.inf])
    assert sp.tau.tolist() == [1.0, 5.0, 3.0]


def test_a_fault_after_n_rejections_in_a_row_and_recovery():
    n = 5
    sp, tr = make_sp(fault_after_cycles=n)
    q0 = np.array([0.2, 0.1, 0.0])
    settle(sp, tr, q0)
    counts = counts_with_nan_position(tr, q0)
    counts[1] = np.nan
    for i in range(n):
        assert not sp.fault
        sp.process(counts, np.zeros(3), np.zeros(3))
        assert sp.rejected_in_row[1] == i + 1
    assert sp.fault
    sp.process(counts, np.zeros(3), np.zeros(3))
    assert sp.fault and sp.rejections_total == n + 1
    feed(sp, tr, q0, [0.0, 0.0, 0.0])  # good again
    assert not sp.fault and sp.valid.all() and sp.rejected_in_row.tolist() == [0, 0, 0]


def test_interrupted_rejections_do_not_fault():
    sp, tr = make_sp(fault_after_cycles=3)
    settle(sp, tr, [0, 0, 0])
    for _ in range(10):  # bad, bad, good, ...: never 3 in a row
        for bad in (True, True, False):
            feed(sp, tr, [0, 0, 0], [0, 0, 30.0 if bad else 0.0])
            assert not sp.fault


def test_a_persistent_real_offset_faults_then_re_initialises():
    """A finite, in-range reading that stays far from the prediction (e.g. the arm moved while SP was not
    looking) is rejected as a jump until the fault, then believed: SP recovers instead of coasting."""
    n = 4
    sp, tr = make_sp(fault_after_cycles=n, max_jump_rad=0.05)
    settle(sp, tr, [0.0, 0.0, 0.0])
    for _ in range(n - 1):
        feed(sp, tr, [0.3, 0.0, 0.0], [0.0, 0.0, 0.0])
        assert sp.reject_flags[0] == REJECT_JUMP and not sp.fault
    feed(sp, tr, [0.3, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert sp.fault and sp.q[0] == pytest.approx(0.3, abs=1e-5)  # re-initialised from the reading
    feed(sp, tr, [0.3, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert not sp.fault and sp.valid.all()


# ---- the filter -----------------------------------------------------------------------------------
def smooth_motion(steps: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(steps) * DT
    w = np.array([1.0, 0.7, 1.3])
    a = np.array([0.5, 0.3, 0.4])
    return a * np.sin(np.outer(t, w) + 1.0), a * w * np.cos(np.outer(t, w) + 1.0)


def filter_errors(params: dict, noise_std: float = 0.002, steps: int = 4000):
    sp, tr = make_sp(**params)
    q, qd = smooth_motion(steps)
    rng = np.random.default_rng(0)
    e_q, e_v, e_raw = [], [], []
    for k in range(steps):
        qd_meas = qd[k] + noise_std * rng.standard_normal(3)
        sp.process(tr.joint_to_counts(q[k], CPR), qd_meas, np.zeros(3))
        e_q.append(sp.q - q[k])
        e_v.append(sp.qd - qd[k])
        e_raw.append(qd_meas - qd[k])
    skip = 500  # the filter's start-up transient
    e_q, e_v, e_raw = (np.array(x)[skip:] for x in (e_q, e_v, e_raw))
    resolution = 2 * np.pi / (CPR * np.abs(np.array(GEARS)))
    return e_q, e_v, e_raw, resolution


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def test_the_filter_reduces_velocity_noise_on_a_smooth_motion():
    _, e_v, e_raw, _ = filter_errors({"accel_std_rad_s2": 2.0, "velocity_std_rad_s": 0.002})
    assert rms(e_v) < 0.5 * rms(e_raw)
    # The shipped design (white acceleration of 200 rad/s²: fast arms) still helps with fine encoders.
    _, e_v, e_raw, _ = filter_errors({})
    assert rms(e_v) < 0.85 * rms(e_raw)


def test_the_filtered_position_stays_within_one_encoder_step():
    for params in ({}, {"accel_std_rad_s2": 2.0}):
        e_q, _, _, resolution = filter_errors(params)
        assert np.all(np.abs(e_q).max(axis=0) <= resolution)


def test_filter_kind_none_passes_the_readings_through():
    sp, tr = make_sp(kind="none")
    q, qd = smooth_motion(10)
    for k in range(10):
        counts = tr.joint_to_counts(q[k], CPR)
        sp.process(counts, qd[k], np.zeros(3))
        assert np.allclose(sp.q, sp.q_raw, atol=1e-15) and np.allclose(sp.qd, qd[k], atol=1e-15)


def filterpy_steady_state_gain(dt: float, p: FilterParameters, std_q: float) -> np.ndarray:
    """filterpy's predict/update recursion iterated until its gain stands still."""
    kf = KalmanFilter(dim_x=2, dim_z=2)
    kf.F = np.array([[1.0, dt], [0.0, 1.0]])
    kf.H = np.eye(2)
    kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=p.accel_std_rad_s2**2)
    kf.R = np.diag([std_q**2, p.velocity_std_rad_s**2])
    K_prev = np.zeros((2, 2))
    for _ in range(100_000):
        kf.predict()
        kf.update(np.zeros(2))
        if np.allclose(kf.K, K_prev, rtol=1e-10, atol=1e-15):
            return np.array(kf.K)
        K_prev = kf.K.copy()
    raise AssertionError("filterpy's recursion did not settle")


@pytest.mark.parametrize("gap", [1, 2, 7, 16])
def test_the_steady_state_gain_is_the_riccati_solution(gap: int):
    """The doubling design = filterpy's recursion to convergence = the discrete algebraic Riccati
    equation's gain (scipy), at the sample period of a gap of 1 to 16 servo periods (filterpy's recursion
    settles to 1e-10 relative there; the gains of longer gaps are less well determined by any solver)."""
    p = FilterParameters(accel_std_rad_s2=50.0, velocity_std_rad_s=0.004)
    std_q = 1e-5
    dt = DT * gap
    K = steady_state_gains(np.array([dt]), p, np.array([std_q]))[0, 0]
    np.testing.assert_allclose(K, filterpy_steady_state_gain(dt, p, std_q), rtol=1e-8, atol=1e-12)
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = Q_discrete_white_noise(dim=2, dt=dt, var=p.accel_std_rad_s2**2)
    R = np.diag([std_q**2, p.velocity_std_rad_s**2])
    P = sla.solve_discrete_are(F.T, np.eye(2), Q, R)  # the predicted (prior) covariance
    K_ref = P @ np.linalg.inv(P + R)
    assert np.allclose(K, K_ref, rtol=1e-6, atol=1e-12)


def test_per_joint_gains_follow_each_joints_encoder_resolution():
    sp, _ = make_sp()
    # Joint 3's steps are coarser than joint 2's (smaller gear): it trusts the encoder less.
    assert sp.K[0, 2] < sp.K[0, 1]


# ---- the wrist ------------------------------------------------------------------------------------
def test_wrist_temporal_integration_and_bad_readings():
    wrist = StrainGaugeWrist(default_gauge_calibration(8, seed=7))
    sp = WristSensoryProcessing(wrist, window=4)
    F1 = np.array([1.0, -2.0, 9.81, 0.1, 0.0, -0.05])
    F2 = np.array([3.0, 0.0, 9.81, 0.1, 0.2, 0.05])
    W1, W2 = wrist.gauges_from_wrench(F1), wrist.gauges_from_wrench(F2)
    sp.process(W1)
    assert sp.valid and np.allclose(sp.wrench, F1)
    sp.process(W2)
    assert np.allclose(sp.wrench, (F1 + F2) / 2)
    for _ in range(4):
        sp.process(W2)
    assert np.allclose(sp.wrench, F2)  # the window has moved past F1
    before = sp.wrench.copy()
    bad = W2.copy()
    bad[3] = np.nan
    sp.process(bad)
    assert not sp.valid and np.array_equal(sp.wrench, before)
