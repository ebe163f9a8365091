"""SP's joint and wrist processing against independent references: closed forms, filterpy, numpy.

Nothing here is a copy of the implementation. The references are

- the steady-state gain: the discrete algebraic Riccati equation solved in this file by structure-
  preserving doubling (cross-checked against ``scipy.linalg.solve_discrete_are`` where scipy is well
  conditioned), with the noise model written out: white acceleration of variance σ_a²
  (Q = σ_a² [dt⁴/4 dt³/2; dt³/2 dt²]) and R = diag(σ_θ², σ_θ̇²), σ_θ = encoder step / √12;
- the filter's response in closed form: with H = I and exact readings the estimation error obeys
  e_k = (I - K) F e_{k-1} + K n_k, so a ramp is tracked with zero error, a bad reading n decays as
  ((I - K) F)^j K n, and a constant acceleration a leaves the lag e = -(I - (I - K) F)⁻¹ (I - K) w,
  w = [a dt²/2; a dt];
- ``filterpy.kalman.KalmanFilter`` with the same F, H, Q, R stepped side by side (the full covariance
  recursion from the steady-state covariance), and, on a run with every kind of bad reading, a
  per-joint model of the comparators' rules (TN 1258 §2.1, the module docstring of
  :mod:`nasrem.sp.joint_processing`) around filterpy's steady-state predict/update;
- the encoders: θ = C diag(1/G) 2π counts / cpr, within half a count per motor of the truth;
- the wrist: F = R_w (W - W₀) in numpy and a plain moving average of the last ``window`` good ones.

Tolerances are stated where they are used; they are those of the references' own rounding (the
doubling solver agrees with the design to ~1e-11 relative), not of an order of operations.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from filterpy.kalman import KalmanFilter

from nasrem.sp.joint_processing import (
    MAX_GAP_S,
    REJECT_JUMP,
    REJECT_NAN,
    REJECT_RANGE,
    REJECT_VELOCITY,
    FilterParameters,
    JointSensoryProcessing,
    WristSensoryProcessing,
)
from nasrem.wm.actuators import ActuatorTransmission
from nasrem.wm.forces import StrainGaugeWrist, default_gauge_calibration

DT = 0.001
CPR = 4096.0 * 4
GEARS = np.array([62.6, -107.8, 53.7, 76.0, 71.9, 76.7])  # PUMA 560
COUPLING = np.eye(6)
COUPLING[5, 4] = 0.0139  # a coupled wrist: motor 5 also turns joint 6
LOWER = np.array([-2.8, -3.9, -0.9, -1.9, -1.7, -4.6])
UPPER = -LOWER
#: θ = K_T θ_m, written from the definition (C diag(1/G)), not taken from ActuatorTransmission.
K_T = COUPLING / GEARS[np.newaxis, :]
#: Encoder noise of each joint for the design: one motor count seen at the joint, / √12 (uniform).
QUANT_STD = np.abs(2 * np.pi / (CPR * GEARS)) / np.sqrt(12.0)
#: A filter slow enough for its closed-form response to be visible (ρ((I - K) F) = 0.905).
#: The filter's horizon at this file's 1 kHz: a longer gap restarts it at the readings.
MAX_GAP_PERIODS = round(MAX_GAP_S / DT)
SLOW = FilterParameters(position_std_rad=1e-4, velocity_std_rad_s=0.01, accel_std_rad_s2=20.0)


def make_sp(params: FilterParameters | None = None) -> JointSensoryProcessing:
    tr = ActuatorTransmission(GEARS, COUPLING)
    return JointSensoryProcessing(DT, tr, CPR, LOWER, UPPER, params or FilterParameters())


def counts_of(q: np.ndarray, quantise: bool = True) -> np.ndarray:
    """Motor encoder counts of joint positions q (whole counts, or exact for ``quantise=False``)."""
    c = np.linalg.solve(K_T, q) * CPR / (2 * np.pi)
    return np.rint(c) if quantise else c


def joint_of(counts: np.ndarray) -> np.ndarray:
    return K_T @ (2 * np.pi * counts / CPR)


# ---- the independent steady-state gain ----------------------------------------------------------
def transition(dt: float) -> np.ndarray:
    return np.array([[1.0, dt], [0.0, 1.0]])


def white_acceleration_q(dt: float, sigma_a: float) -> np.ndarray:
    """Q of a piecewise-constant white acceleration of standard deviation σ_a over one period."""
    return sigma_a**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])


def riccati_prior(F: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The steady prior covariance P of P = F P Fᵀ - F P (P + R)⁻¹ P Fᵀ + Q (H = I), by the structure-
    preserving doubling algorithm (Chu, Fan & Lin 2005): quadratic convergence, and no ill-conditioned
    Schur reordering when R is tiny (the encoders: σ_θ ~ 1e-7 rad)."""
    A, G, H, eye = F.T.copy(), np.linalg.inv(R), Q.copy(), np.eye(len(F))
    for _ in range(100):
        W = np.linalg.inv(eye + G @ H)
        A, G, H_next = A @ W @ A, G + A @ W @ G @ A.T, H + A.T @ H @ W @ A
        if np.allclose(H_next, H, rtol=1e-15, atol=0.0):
            return H_next
        H = H_next
    raise AssertionError("doubling did not converge")


def reference_gain(params: FilterParameters, position_std: float, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """(K, P⁺): the steady-state Kalman gain and posterior covariance of the joint filter's design."""
    if params.kind != "kalman":
        return np.eye(2), np.zeros((2, 2))
    R = np.diag([position_std**2, params.velocity_std_rad_s**2])
    P = riccati_prior(transition(dt), white_acceleration_q(dt, params.accel_std_rad_s2), R)
    K = P @ np.linalg.inv(P + R)
    return K, (np.eye(2) - K) @ P


def joint_gains(params: FilterParameters, gap: int = 1) -> list[np.ndarray]:
    """Each joint's gain for a sample ``gap`` periods after the last one (the filter at that period)."""
    stds = QUANT_STD if params.position_std_rad is None else np.full(6, params.position_std_rad)
    return [reference_gain(params, float(s), DT * gap)[0] for s in stds]


def test_the_doubling_solver_agrees_with_scipy_where_scipy_is_well_conditioned() -> None:
    """The reference solver itself: scipy's Schur method on a problem scaled to R = I (to 1e-12)."""
    for params, std in [(SLOW, 1e-4), (FilterParameters(accel_std_rad_s2=2.0, velocity_std_rad_s=0.002), 1e-5)]:
        F, Q = transition(DT), white_acceleration_q(DT, params.accel_std_rad_s2)
        R = np.diag([std**2, params.velocity_std_rad_s**2])
        S = np.diag(1.0 / np.sqrt(np.diag(R)))  # x' = S x: unit measurement noise
        S_inv = np.linalg.inv(S)
        P_scipy = S_inv @ sla.solve_discrete_are((S @ F @ S_inv).T, np.eye(2), S @ Q @ S, np.eye(2)) @ S_inv
        P = riccati_prior(F, Q, R)
        np.testing.assert_allclose(P, P_scipy, rtol=1e-10)
        # and it is the fixed point of the filter's own covariance recursion
        K = P @ np.linalg.inv(P + R)
        np.testing.assert_allclose(F @ (np.eye(2) - K) @ P @ F.T + Q, P, rtol=1e-10)


@pytest.mark.parametrize(
    "params",
    [
        FilterParameters(),  # the shipped design: each joint's quantisation noise
        FilterParameters(accel_std_rad_s2=2.0, velocity_std_rad_s=0.002),
        SLOW,  # an explicit encoder noise, the same for every joint
    ],
    ids=["shipped", "quiet", "slow"],
)
def test_every_joints_gain_is_the_riccati_solution_for_its_encoder(params: FilterParameters) -> None:
    """K per joint [rows K00 K01 K10 K11] against the doubling solution, to 1e-9 relative (the design
    iterates filterpy's recursion to a relative change of 1e-12 per step: measured ≤ 6e-11)."""
    sp = make_sp(params)
    for i, K in enumerate(joint_gains(params)):
        np.testing.assert_allclose(sp.K[:, i], K.ravel(), rtol=1e-9, err_msg=f"joint {i + 1}")
    # a coarser encoder step (smaller |G|) makes the filter trust the position reading less
    if params.position_std_rad is None:
        order = np.argsort(np.abs(GEARS))
        assert np.all(np.diff(sp.K[0, order]) > 0)


def test_filter_kind_none_has_the_identity_gain() -> None:
    sp = make_sp(FilterParameters(kind="none"))
    np.testing.assert_array_equal(sp.K, np.tile(np.eye(2).reshape(4, 1), (1, 6)))


# ---- the filter's response in closed form ---------------------------------------------------------
def ramp(k: int, q0: np.ndarray, v: np.ndarray, a: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    t = k * DT
    return q0 + v * t + 0.5 * a * t**2, v + a * t


def test_a_ramp_is_tracked_with_zero_error_and_a_bad_velocity_reading_decays_as_the_impulse_response() -> None:
    """Exact readings of a constant-velocity motion: the estimate converges to the truth (the model is
    exact), to 1e-12 rad; a velocity reading off by δ at sample k0 then leaves the error
    e_{k0+j} = ((I - K) F)^j K [0; δ], to 1e-9 of |K δ| (+1e-13 absolute)."""
    sp = make_sp(SLOW)
    K = joint_gains(SLOW)[0]
    M = (np.eye(2) - K) @ transition(DT)
    q0, v = np.array([0.1, -0.3, 0.2, 0.5, -0.4, 1.0]), np.array([0.8, -0.5, 0.3, 1.2, -1.0, 0.6])
    k0, delta = 600, np.array([0.01, -0.02, 0.015, 0.01, -0.01, 0.02])  # [rad/s], believable readings
    for k in range(k0 + 150):
        q, qd = ramp(k, q0, v)
        z_qd = qd + delta if k == k0 else qd
        sp.process(counts_of(q, quantise=False), z_qd, np.zeros(6))
        assert sp.valid.all(), k
        e = np.stack([sp.q - q, sp.qd - qd])  # (2, 6): [θ; θ̇] errors per joint
        if k == k0 - 1:
            np.testing.assert_allclose(e, 0.0, atol=1e-12)
        if k >= k0:
            expected = np.linalg.matrix_power(M, k - k0) @ K @ np.stack([np.zeros(6), delta])
            scale = np.abs(K @ np.stack([np.zeros(6), delta])).max()
            np.testing.assert_allclose(e, expected, rtol=0, atol=1e-9 * scale + 1e-13, err_msg=f"sample {k}")


def test_a_constant_acceleration_is_tracked_with_the_closed_form_lag() -> None:
    """The constant-velocity model under a constant acceleration a lags by
    e = -(I - (I - K) F)⁻¹ (I - K) [a dt²/2; a dt] once the transient has died (ρ = 0.905 per sample:
    after 800 samples it is below 1e-30), to 1e-8 relative (+ the rounding of θ ~ 1, 1e-13 rad)."""
    sp = make_sp(SLOW)
    K = joint_gains(SLOW)[0]
    F = transition(DT)
    q0, v = np.array([-0.5, 0.2, -0.3, 0.0, 0.4, -1.0]), np.array([0.3, 0.0, -0.2, 0.5, -0.6, 0.1])
    a = np.array([0.5, -0.8, 0.3, 1.0, -0.4, 0.7])  # [rad/s²]
    for k in range(1000):
        q, qd = ramp(k, q0, v, a)
        sp.process(counts_of(q, quantise=False), qd, np.zeros(6))
        if k >= 800:
            w = np.stack([a * DT**2 / 2, a * DT])
            lag = -np.linalg.solve(np.eye(2) - (np.eye(2) - K) @ F, (np.eye(2) - K) @ w)
            np.testing.assert_allclose(sp.q - q, lag[0], rtol=1e-8, atol=1e-13)
            np.testing.assert_allclose(sp.qd - qd, lag[1], rtol=1e-8, atol=1e-10)
    assert np.all(np.abs(lag[1]) > 1e-5)  # [rad/s]: a lag there is to see


def test_the_filter_matches_filterpy_stepped_side_by_side_on_noisy_quantised_readings() -> None:
    """filterpy's KalmanFilter, one per joint, with F, H = I, Q, R as designed and P at its steady state,
    running its full predict/update covariance recursion on the same readings (quantised encoders,
    velocity noise of σ_θ̇): the same θ to 1e-12 rad and θ̇ to 1e-9 rad/s over 2000 samples (θ̇'s gain
    K10 is ~800 /s: it amplifies θ's rounding), and filterpy's gain stays the design's."""
    params = FilterParameters()
    sp = make_sp(params)
    rng = np.random.default_rng(21)
    w, amp = rng.uniform(0.5, 2.0, 6), rng.uniform(0.2, 0.8, 6)
    kfs = []
    for i in range(6):
        K, P = reference_gain(params, float(QUANT_STD[i]))
        kf = KalmanFilter(dim_x=2, dim_z=2)
        kf.F, kf.H = transition(DT), np.eye(2)
        kf.Q = white_acceleration_q(DT, params.accel_std_rad_s2)
        kf.R = np.diag([QUANT_STD[i] ** 2, params.velocity_std_rad_s**2])
        kf.P = P
        kfs.append((kf, K))
    for k in range(2000):
        t = k * DT
        q, qd = amp * np.sin(w * t + 1.0), amp * w * np.cos(w * t + 1.0)
        counts = counts_of(q)
        z_qd = qd + params.velocity_std_rad_s * rng.standard_normal(6)
        sp.process(counts, z_qd, np.zeros(6))
        z_q = joint_of(counts)
        for i, (kf, _) in enumerate(kfs):
            if k == 0:  # both start from SP's state after the first reading (tested on its own)
                kf.x = np.array([[sp.q[i]], [sp.qd[i]]])
                continue
            kf.predict()
            kf.update(np.array([z_q[i], z_qd[i]]))
            assert sp.q[i] == pytest.approx(kf.x[0, 0], abs=1e-12), (k, i)
            assert sp.qd[i] == pytest.approx(kf.x[1, 0], abs=1e-9), (k, i)
        assert sp.valid.all()
    for kf, K in kfs:
        np.testing.assert_allclose(kf.K, K, rtol=1e-9)


# ---- the comparators' rules, on a run with every kind of bad reading --------------------------------
class SpecJointModel:
    """What SP must do, joint by joint, written from its specification (not from its code):

    - θ from the counts θ = C diag(1/G) 2π c / cpr; a non-finite count makes every joint its motor turns
      unreadable (NaN), and only those;
    - the first sample starts the state at the readings (0 where unreadable): no time has passed, so
      the prediction is the state itself; so does a sample more than ``MAX_GAP_PERIODS`` periods after
      the last one;
    - each sample: prediction over ``gap`` periods, x⁻ = F(gap dt) x; the reading is rejected (flags)
      when θ or θ̇ is not finite, θ is beyond the limits by more than the margin, |θ - θ⁻| exceeds the
      jump threshold or |θ̇| the velocity limit; a good reading updates x = x⁻ + K (z - x⁻) (filterpy's
      steady-state update with the gain of the filter at the period gap dt), a rejected one leaves the
      prediction;
    - τ passes where finite (else the last good value stays);
    - rejections in a row per joint; ``fault`` while any joint has ``fault_after_cycles`` of them; a
      faulted joint rejected for a jump only (finite, in range, believable speed) restarts at its
      readings (a real offset, not a bad sensor).
    """

    def __init__(self, params: FilterParameters) -> None:
        self.kfs = []
        for _ in range(6):
            kf = KalmanFilter(dim_x=2, dim_z=2)
            kf.H = np.eye(2)
            self.kfs.append(kf)
        self.set_parameters(params)
        self.initialised = False
        self.tau = np.zeros(6)
        self.in_row = np.zeros(6, dtype=int)
        self.total = 0
        self.fault = False
        self.flags = np.zeros(6, dtype=int)
        self.q_raw = np.zeros(6)

    def set_parameters(self, params: FilterParameters) -> None:
        self.p = params
        self.gains: dict[int, list[np.ndarray]] = {}

    def gain(self, gap: int) -> list[np.ndarray]:
        if gap not in self.gains:
            self.gains[gap] = joint_gains(self.p, gap)
        return self.gains[gap]

    @property
    def q(self) -> np.ndarray:
        return np.array([kf.x[0, 0] for kf in self.kfs])

    @property
    def qd(self) -> np.ndarray:
        return np.array([kf.x[1, 0] for kf in self.kfs])

    def process(self, counts: np.ndarray, z_qd: np.ndarray, tau: np.ndarray, gap: int) -> None:
        p = self.p
        dead = ~np.isfinite(counts)
        z_q = joint_of(np.where(dead, 0.0, counts))
        z_q[(K_T[:, dead] != 0).any(axis=1)] = np.nan
        self.q_raw = z_q
        if not self.initialised or gap > MAX_GAP_PERIODS:
            for i, kf in enumerate(self.kfs):
                kf.x = np.array([[z_q[i] if np.isfinite(z_q[i]) else 0.0], [z_qd[i] if np.isfinite(z_qd[i]) else 0.0]])
            self.initialised = True
            gap = 0  # no time has passed since the state was read
        flags = np.zeros(6, dtype=int)
        gains = self.gain(max(gap, 1))  # at gap 0 every finite innovation is zero: any gain
        for i, kf in enumerate(self.kfs):
            kf.F = transition(DT * gap)
            kf.K = gains[i]
            kf.predict_steadystate()
            zq, zv = z_q[i], z_qd[i]
            if not (np.isfinite(zq) and np.isfinite(zv)):
                flags[i] |= REJECT_NAN
            if zq < LOWER[i] - p.limit_margin_rad or zq > UPPER[i] + p.limit_margin_rad:
                flags[i] |= REJECT_RANGE
            if abs(zq - kf.x[0, 0]) > p.max_jump_rad:
                flags[i] |= REJECT_JUMP
            if abs(zv) > p.max_velocity_rad_s:
                flags[i] |= REJECT_VELOCITY
            if not flags[i]:
                kf.update_steadystate(np.array([zq, zv]))
        bad = flags != 0
        self.flags = flags
        self.tau = np.where(np.isfinite(tau), tau, self.tau)
        self.in_row = np.where(bad, self.in_row + 1, 0)
        self.total += int(bad.sum())
        self.fault = bool((self.in_row >= p.fault_after_cycles).any())
        for i in np.flatnonzero((self.in_row >= p.fault_after_cycles) & (flags == REJECT_JUMP)):
            self.kfs[i].x = np.array([[z_q[i]], [z_qd[i]]])


def corrupted_run(steps: int, seed: int):
    """(counts, qd, tau, gap) per step: a smooth motion with measurement noise and, at random, every kind
    of bad reading SP must catch, missed samples, and a persistent offset (a moved arm)."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * DT
    w = rng.uniform(0.5, 2.0, 6)
    a = rng.uniform(0.2, 0.8, 6)
    q = a * np.sin(np.outer(t, w) + 1.0)
    qd = a * w * np.cos(np.outer(t, w) + 1.0)
    offset = np.zeros(6)
    for k in range(steps):
        if k % 700 == 350:  # the arm "moves while SP is not looking": a persistent jump → fault → re-init
            offset[rng.integers(6)] += 0.3
        qk = q[k] + offset
        counts = counts_of(qk)
        qdk = qd[k] + 0.004 * rng.standard_normal(6)
        tau = rng.normal(scale=5.0, size=6)
        gap = 1
        event = rng.integers(40)
        j = rng.integers(6)
        if event == 0:
            counts[j] = np.nan  # a dead encoder channel
        elif event == 1:
            qdk[j] = np.nan
        elif event == 2:
            counts[j] = np.inf
        elif event == 3:
            counts[j] += rng.choice([-1, 1]) * rng.uniform(0.1, 0.5) * CPR * abs(GEARS[j]) / (2 * np.pi)  # spike
        elif event == 4:
            qdk[j] = rng.choice([-1, 1]) * 30.0  # faster than the velocity limit
        elif event == 5:
            counts[j] = counts_of(np.where(np.arange(6) == j, UPPER + 0.2, qk))[j]  # out of range
        elif event == 6:
            tau[j] = rng.choice([np.nan, np.inf, -np.inf])
        elif event == 7:
            gap = int(rng.integers(2, 5))  # SP missed samples
        elif event == 8 and rng.random() < 0.2:
            # SP starved, or paused beyond the filter's horizon. (Gains for gaps of 20-64 periods are
            # well determined only to ~1e-6 relative, by any solver: the θ̇ column's small entries.)
            gap = int(rng.choice([rng.integers(5, 17), rng.integers(MAX_GAP_PERIODS + 1, MAX_GAP_PERIODS + 20)]))
        yield counts, qdk, tau, gap


def assert_agrees(sp: JointSensoryProcessing, spec: SpecJointModel, step: int) -> None:
    """Decisions exactly; θ to 1e-11 rad and θ̇ to 1e-8 rad/s (the two designs' gains agree to ~1e-12
    relative for one period, ~1e-8 for 16, and K10 ~ 800 /s carries θ's differences into θ̇: measured
    ≤ 2e-12 rad, 3e-9 rad/s on these runs, whose gaps of up to 16 periods carry innovations of ~0.02 rad)."""
    where = f"step {step}"
    np.testing.assert_array_equal(sp.reject_flags, spec.flags, err_msg=where)
    np.testing.assert_array_equal(sp.valid, spec.flags == 0, err_msg=where)
    np.testing.assert_array_equal(sp.rejected_in_row, spec.in_row, err_msg=where)
    assert (sp.fault, sp.rejections_total) == (spec.fault, spec.total), where
    np.testing.assert_allclose(sp.q_raw, spec.q_raw, rtol=0, atol=1e-14, err_msg=where)
    np.testing.assert_allclose(sp.q, spec.q, rtol=0, atol=1e-11, err_msg=where)
    np.testing.assert_allclose(sp.qd, spec.qd, rtol=0, atol=1e-8, err_msg=where)
    np.testing.assert_array_equal(sp.tau, spec.tau, err_msg=where)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_corrupted_run_follows_the_specification(seed: int) -> None:
    """3000 samples with NaN/inf channels, spikes, over-speed and out-of-range readings, bad torques,
    missed samples, real offsets (fault, then re-initialisation), and a change of the WM's request
    mid-run (no filter, tighter thresholds, then back)."""
    params = FilterParameters(fault_after_cycles=8)
    sp, spec = make_sp(params), SpecJointModel(params)
    seen = 0
    faults = 0
    for k, (counts, qd, tau, gap) in enumerate(corrupted_run(3000, seed)):
        if k == 1500:
            other = FilterParameters(kind="none", max_jump_rad=0.2, max_velocity_rad_s=10.0, fault_after_cycles=5)
            sp.set_parameters(other)
            spec.set_parameters(other)
        if k == 2000:
            sp.set_parameters(params)
            spec.set_parameters(params)
        sp.process(counts, qd, tau, gap)
        spec.process(counts, qd, tau, gap)
        assert_agrees(sp, spec, k)
        seen |= int(np.bitwise_or.reduce(sp.reject_flags))
        faults += sp.fault
    # The run exercised what it is meant to: each rejection reason, and faults.
    for flag in (REJECT_NAN, REJECT_RANGE, REJECT_JUMP, REJECT_VELOCITY):
        assert seen & flag, flag
    assert faults > 0 and sp.rejections_total > 100


def test_a_first_sample_with_a_dead_channel_follows_the_specification() -> None:
    sp, spec = make_sp(), SpecJointModel(FilterParameters())
    for k, (counts, qd, tau, gap) in enumerate(corrupted_run(50, 3)):
        if k == 0:
            counts[4] = np.nan  # motor 5 drives joints 5 and 6
        sp.process(counts, qd, tau, gap)
        spec.process(counts, qd, tau, gap)
        assert_agrees(sp, spec, k)
        if k == 0:
            assert sp.valid.tolist() == [True] * 4 + [False] * 2


def test_the_first_sample_of_a_moving_arm_is_taken_as_read() -> None:
    q, v = np.array([0.1, -0.3, 0.2, 0.5, -0.4, 1.0]), np.array([0.8, -0.5, 0.3, 1.2, -1.0, 0.6])
    sp = make_sp()
    sp.process(counts_of(q, quantise=False), v, np.zeros(6))
    np.testing.assert_allclose(sp.q, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sp.qd, v, rtol=0, atol=1e-9)


# ---- a starved SP: gaps between processed samples ------------------------------------------------
def test_the_gain_of_every_gap_makes_the_filters_error_contract_where_the_one_period_gain_diverges() -> None:
    """The estimation error after a gap of g periods is e⁺ = (I - K) F(g dt) e⁻ (exact readings). With
    the gain designed for g periods ρ < 1 for every gap up to the horizon; the one-period gain, which SP
    used over every gap until the overload issue, has ρ > 1 for g = 2 on this file's joint 2 and on a
    fine encoder (σ_θ = 2.4e-7 rad, the PUMA node set's: K10 ≈ 1/dt, so the velocity correction
    over-shoots by the factor g: ρ = 2.4 for g = 2, 7.2 for g = 5)."""

    def rho(K: np.ndarray, g: int) -> float:
        return float(max(abs(np.linalg.eigvals((np.eye(2) - K) @ transition(DT * g)))))

    gains = {g: joint_gains(FilterParameters(), g) for g in range(1, MAX_GAP_PERIODS + 1)}
    for g, Ks in gains.items():
        assert max(rho(K, g) for K in Ks) < 1.0, g
    assert rho(gains[1][1], 2) > 1.1
    fine = FilterParameters(position_std_rad=2.4e-7)
    assert rho(joint_gains(fine, 1)[0], 2) > 2.0 and rho(joint_gains(fine, 2)[0], 2) < 1.0
    sp = make_sp()
    # SP's design agrees (to 1e-6 relative up to 16 periods; to 1e-4 at the horizon, where the two
    # solvers, and scipy's, disagree by ~2e-5 on the small entries)
    for g, rtol in ((1, 1e-9), (2, 1e-8), (9, 1e-6), (16, 1e-6), (MAX_GAP_PERIODS, 1e-4)):
        for i, K in enumerate(gains[g]):
            where = f"gap {g}, joint {i + 1}"
            np.testing.assert_allclose(sp.K_by_gap[g - 1][:, i], K.ravel(), rtol=rtol, err_msg=where)


def test_a_starved_sp_tracks_a_moving_arm() -> None:
    """A smooth motion read every period (quantised counts, measured θ̇ with 0.004 rad/s noise) of which
    SP processes a random 55 %, gaps of up to 9 periods: θ̇ stays within 0.02 rad/s of the truth and θ
    within 2 encoder steps (with the one-period gain over each gap θ̇ was off by 2-8 rad/s within 30 ms)."""
    rng = np.random.default_rng(7)
    sp = make_sp()
    t = np.arange(4000) * DT
    w, a = rng.uniform(1.0, 3.0, 6), rng.uniform(0.2, 0.6, 6)
    q, qd = a * np.sin(np.outer(t, w)), a * w * np.cos(np.outer(t, w))
    last, worst_v, worst_q = -1, 0.0, 0.0
    for k in range(len(t)):
        if k > 0 and rng.random() < 0.45 and k - last < 9:
            continue  # SP missed this sample
        sp.process(counts_of(q[k]), qd[k] + 0.004 * rng.standard_normal(6), np.zeros(6), k - last if last >= 0 else 1)
        last = k
        assert sp.valid.all() and not sp.fault, k
        if k > 100:
            worst_v = max(worst_v, float(np.abs(sp.qd - qd[k]).max()))
            worst_q = max(worst_q, float((np.abs(sp.q - q[k]) / (2 * np.pi / (CPR * np.abs(GEARS)))).max()))
    assert worst_v < 0.02 and worst_q < 2.0, (worst_v, worst_q)


def test_after_a_gap_beyond_the_horizon_the_readings_are_taken_as_read() -> None:
    q, v = np.array([0.1, -0.3, 0.2, 0.5, -0.4, 1.0]), np.array([0.8, -0.5, 0.3, 1.2, -1.0, 0.6])
    sp = make_sp()
    for _ in range(50):
        sp.process(counts_of(np.zeros(6), quantise=False), np.zeros(6), np.zeros(6))
    sp.process(counts_of(q, quantise=False), v, np.zeros(6), MAX_GAP_PERIODS + 1)
    assert sp.valid.all() and not sp.reject_flags.any()
    np.testing.assert_allclose(sp.q, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sp.qd, v, rtol=0, atol=1e-12)


# ---- the comparators on hand-built readings, at their thresholds ------------------------------------
def settled(params: FilterParameters, q: np.ndarray, v: np.ndarray, samples: int = 300) -> JointSensoryProcessing:
    """SP after ``samples`` exact readings of a ramp through q (at the last one) at speed v."""
    sp = make_sp(params)
    for k in range(-samples + 1, 1):
        sp.process(counts_of(q + v * k * DT, quantise=False), v, np.zeros(6))
    np.testing.assert_allclose(sp.q, q, atol=1e-12)
    return sp


EPS = 1e-9  # [rad], [rad/s]: on either side of a threshold (far above rounding, ~1e-16)


def test_a_reading_within_the_jump_threshold_of_the_prediction_over_the_gap_passes_and_beyond_it_is_rejected() -> None:
    params = FilterParameters(max_jump_rad=0.01)
    q, v = np.full(6, 0.2), np.full(6, 10.0)  # [rad/s]: 3 missed periods move θ by 0.03 rad
    for gap in (1, 4):
        for offset, rejected in [(0.01 - EPS, False), (0.01 + EPS, True), (EPS - 0.01, False), (-0.01 - EPS, True)]:
            sp = settled(params, q, v, samples=30)
            predicted = q + v * gap * DT
            z = predicted.copy()
            z[2] += offset
            sp.process(counts_of(z, quantise=False), v, np.zeros(6), gap)
            assert sp.reject_flags.tolist() == [0, 0, REJECT_JUMP if rejected else 0, 0, 0, 0], (gap, offset)
            if rejected:  # the prediction stands in
                assert sp.q[2] == pytest.approx(predicted[2], abs=1e-12) and sp.qd[2] == pytest.approx(v[2], abs=1e-9)
    # A reading that is right for a gap of 4 periods is a jump for a gap of 1.
    sp = settled(params, q, v, samples=30)
    sp.process(counts_of(q + v * 4 * DT, quantise=False), v, np.zeros(6), 1)
    assert (sp.reject_flags == REJECT_JUMP).all()


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_a_reading_beyond_the_limit_by_more_than_the_margin_is_rejected_for_range_only(side: str) -> None:
    params = FilterParameters(limit_margin_rad=0.1)
    edge = UPPER + 0.1 if side == "upper" else LOWER - 0.1
    inward = -1.0 if side == "upper" else 1.0
    sp = settled(params, edge + inward * 1e-6, np.zeros(6))  # inside the margin: believed
    assert sp.valid.all()
    sp.process(counts_of(edge + inward * EPS, quantise=False), np.zeros(6), np.zeros(6))
    assert sp.valid.all()
    sp.process(counts_of(edge - inward * EPS, quantise=False), np.zeros(6), np.zeros(6))
    assert (sp.reject_flags == REJECT_RANGE).all()


def test_a_velocity_reading_beyond_the_limit_is_rejected() -> None:
    params = FilterParameters(max_velocity_rad_s=20.0)
    for z_qd, rejected in [(20.0 - EPS, False), (20.0 + EPS, True), (-20.0 + EPS, False), (-20.0 - EPS, True)]:
        sp = settled(params, np.full(6, 0.1), np.zeros(6))
        qd = np.zeros(6)
        qd[3] = z_qd
        sp.process(counts_of(np.full(6, 0.1), quantise=False), qd, np.zeros(6))
        assert sp.reject_flags.tolist() == [0, 0, 0, REJECT_VELOCITY if rejected else 0, 0, 0], z_qd


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("channel", ["position", "velocity"])
def test_a_non_finite_reading_is_rejected_and_the_prediction_stands_in(bad: float, channel: str) -> None:
    q, v = np.full(6, 0.3), np.linspace(-1.0, 1.0, 6)
    sp = settled(FilterParameters(), q, v)
    counts, qd = counts_of(q + v * DT, quantise=False), v.copy()
    if channel == "position":
        counts[1] = bad  # motor 2 turns joint 2 only
    else:
        qd[1] = bad
    sp.process(counts, qd, np.zeros(6))
    assert sp.reject_flags[1] & REJECT_NAN and not sp.valid[1]  # ±inf: also out of range / too fast
    assert sp.valid[[0, 2, 3, 4, 5]].all()
    assert sp.q[1] == pytest.approx(q[1] + v[1] * DT, abs=1e-12) and sp.qd[1] == pytest.approx(v[1], abs=1e-9)


# ---- quantisation -----------------------------------------------------------------------------------
def test_the_raw_joint_positions_are_the_counts_seen_through_the_transmission_within_half_a_count() -> None:
    """θ_raw = C diag(1/G) 2π c / cpr (to 2e-15 rad, a few ulps of |θ| ≤ 4.6) and |θ_raw - θ| ≤
    Σ_j |K_ij| π / cpr (half a count of every motor that turns joint i); over 2000 random states the
    bound is nearly reached."""
    rng = np.random.default_rng(5)
    bound = np.abs(K_T) @ np.full(6, np.pi / CPR)
    worst = np.zeros(6)
    sp = make_sp(FilterParameters(kind="none", max_jump_rad=10.0))
    for _ in range(2000):
        q = rng.uniform(LOWER, UPPER)
        counts = counts_of(q)
        sp.process(counts, np.zeros(6), np.zeros(6))
        np.testing.assert_allclose(sp.q_raw, joint_of(counts), rtol=0, atol=2e-15)
        err = np.abs(sp.q_raw - q)
        assert np.all(err <= bound * (1 + 1e-9)), (err, bound)
        worst = np.maximum(worst, err / bound)
        np.testing.assert_allclose(sp.q, sp.q_raw, rtol=0, atol=2e-15)  # no filter: the reading itself
    assert np.all(worst > 0.9)


# ---- the wrist: a plain moving average of the good readings -----------------------------------------
@pytest.mark.parametrize("window", [1, 5, 8])
def test_wrist_temporal_integration_is_the_moving_average_of_the_last_good_readings(window: int) -> None:
    """F = R_w (W - W₀) computed in numpy, averaged over the last ``window`` finite readings (fewer at the
    start); a non-finite reading leaves the wrench and clears ``valid``. To 1e-12 relative. (The readings
    are a load's, R_w⁺ F + W₀: consistent across the gauges, as SP's comparator requires.)"""
    wrist = StrainGaugeWrist(default_gauge_calibration(8, seed=7), offsets=np.linspace(-0.2, 0.3, 8))
    sp = WristSensoryProcessing(wrist, window)
    R_w, W0 = np.array(wrist.calibration), np.array(wrist.offsets)
    rng = np.random.default_rng(4)
    good: list[np.ndarray] = []
    invalid = 0
    for k in range(400):
        W = np.linalg.pinv(R_w) @ rng.normal(scale=2.0, size=6) + W0
        if rng.integers(10) == 0:
            W[rng.integers(8)] = rng.choice([np.nan, np.inf, -np.inf])
        before = sp.wrench.copy()
        sp.process(W)
        if np.isfinite(W).all():
            good.append(R_w @ (W - W0))
            expected = np.mean(good[-window:], axis=0)
            assert sp.valid, k
            np.testing.assert_allclose(sp.wrench, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
        else:
            invalid += 1
            assert not sp.valid, k
            np.testing.assert_array_equal(sp.wrench, before)
    assert 10 < invalid < 100
