"""SP's joint and wrist processing against the implementation it replaced, bit for bit.

The reference classes below are the previous :mod:`nasrem.sp.joint_processing` code, kept verbatim:
one vector operation per gain entry, the comparators' fast path as separate reductions. The current
classes batch the two filter rows and the checks; they must give the same numbers exactly (the same
floating-point operations in the same order), on a long random run with every kind of bad reading the
comparators know, missed samples, faults and their recovery, and a change of the WM's request.
"""

from __future__ import annotations

import numpy as np
import pytest

from nasrem.sp.joint_processing import (
    REJECT_JUMP,
    REJECT_NAN,
    REJECT_RANGE,
    REJECT_VELOCITY,
    FilterParameters,
    JointSensoryProcessing,
    WristSensoryProcessing,
    design_steady_state_gain,
)
from nasrem.wm.actuators import ActuatorTransmission
from nasrem.wm.forces import StrainGaugeWrist, default_gauge_calibration


class ReferenceJointSensoryProcessing:
    """The joint processing as it was before the batched update (commit a22606c), kept verbatim."""

    def __init__(
        self,
        dt: float,
        transmission: ActuatorTransmission,
        counts_per_rev: float,
        lower: np.ndarray,
        upper: np.ndarray,
        params: FilterParameters,
    ) -> None:
        self.dt = dt
        self.n = len(lower)
        self.transmission = transmission
        self.cpr = float(counts_per_rev)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.q = np.zeros(self.n)
        self.qd = np.zeros(self.n)
        self.tau = np.zeros(self.n)
        self.q_raw = np.zeros(self.n)
        self.valid = np.zeros(self.n, dtype=bool)
        self.reject_flags = np.zeros(self.n, dtype=np.uint8)
        self.rejected_in_row = np.zeros(self.n, dtype=np.int64)
        self.rejections_total = 0
        self.fault = False
        self.initialised = False
        self._q_pred = np.zeros(self.n)
        self._qd_pred = np.zeros(self.n)
        self._innov_q = np.zeros(self.n)
        self._innov_qd = np.zeros(self.n)
        self._tmp = np.zeros(self.n)
        self._bad = np.zeros(self.n, dtype=bool)
        self._bad_v = np.zeros(self.n, dtype=bool)
        self.set_parameters(params)

    def set_parameters(self, params: FilterParameters) -> None:
        """Apply a new WM request (outside the cycle's hot path: it designs the gain)."""
        self.params = params
        self._lo_m = self.lower - params.limit_margin_rad
        self._hi_m = self.upper + params.limit_margin_rad
        # Per-joint gains: the encoder resolution differs per joint (gear ratios).
        self.K = np.zeros((4, self.n))
        for i in range(self.n):
            std = params.position_std_rad
            if std is None:
                step = abs(2 * np.pi / (self.cpr * self.transmission.gear_ratios[i]))
                std = step / np.sqrt(12.0)
            K = design_steady_state_gain(self.dt, params, std) if params.kind == "kalman" else np.eye(2)
            self.K[:, i] = K.ravel()

    def process(self, counts: np.ndarray, qd_meas: np.ndarray, tau_meas: np.ndarray, gap: int = 1) -> None:
        """One sample; ``gap`` is the number of servo periods since the last processed one (> 1 when SP
        missed samples: the prediction then spans the whole gap)."""
        p, dt = self.params, self.dt * max(gap, 1)
        if np.isfinite(counts).all():
            self.transmission.counts_to_joint(counts, self.cpr, out=self.q_raw)
        else:
            # A dead channel (NaN) taints only the joints its motor drives, not every joint through
            # the matrix product (0 · NaN = NaN).
            dead = ~np.isfinite(counts)
            self.transmission.counts_to_joint(np.where(dead, 0.0, counts), self.cpr, out=self.q_raw)
            self.q_raw[(self.transmission.matrix[:, dead] != 0.0).any(axis=1)] = np.nan
        z_q, z_qd = self.q_raw, qd_meas
        if not self.initialised:
            self.q[:] = np.where(np.isfinite(z_q), z_q, 0.0)
            self.qd[:] = np.where(np.isfinite(z_qd), z_qd, 0.0)
            self.initialised = True
        # Prediction (the WM's prediction for the comparators).
        np.multiply(self.qd, dt, out=self._q_pred)
        self._q_pred += self.q
        self._qd_pred[:] = self.qd
        np.subtract(z_q, self._q_pred, out=self._innov_q)
        if self._all_good(z_q, z_qd, p):
            self._update_good(z_qd, tau_meas)
            return
        # Comparators (slow path: some reading is suspect; flag each one).
        flags = self.reject_flags
        flags[:] = 0
        bad = self._bad
        np.logical_not(np.isfinite(z_q), out=bad)
        flags[bad] |= REJECT_NAN
        np.logical_not(np.isfinite(z_qd), out=self._bad_v)
        flags[self._bad_v] |= REJECT_NAN
        with np.errstate(invalid="ignore"):
            flags[(z_q < self.lower - p.limit_margin_rad) | (z_q > self.upper + p.limit_margin_rad)] |= REJECT_RANGE
            flags[np.abs(self._innov_q) > p.max_jump_rad] |= REJECT_JUMP
            flags[np.abs(z_qd) > p.max_velocity_rad_s] |= REJECT_VELOCITY
        np.not_equal(flags, 0, out=bad)
        np.logical_not(bad, out=self.valid)
        # Filter update where the reading is good; the prediction stands in where it is not.
        np.subtract(z_qd, self._qd_pred, out=self._innov_qd)
        self._innov_q[bad] = 0.0
        self._innov_qd[bad] = 0.0
        K00, K01, K10, K11 = self.K
        np.multiply(self._innov_q, K00, out=self._tmp)
        np.add(self._q_pred, self._tmp, out=self.q)
        np.multiply(self._innov_qd, K01, out=self._tmp)
        self.q += self._tmp
        np.multiply(self._innov_q, K10, out=self._tmp)
        np.add(self._qd_pred, self._tmp, out=self.qd)
        np.multiply(self._innov_qd, K11, out=self._tmp)
        self.qd += self._tmp
        # Joint torques: passed on where finite.
        finite_tau = np.isfinite(tau_meas)
        self.tau[finite_tau] = tau_meas[finite_tau]
        # Rejections in a row → fault.
        self.rejected_in_row[bad] += 1
        self.rejected_in_row[self.valid] = 0
        self.rejections_total += int(bad.sum())
        self.fault = bool((self.rejected_in_row >= p.fault_after_cycles).any())
        if self.fault:
            # A persistent "jump" that stays finite and in range is real (e.g. after a hang of the arm
            # process): re-initialise those joints from the readings instead of coasting forever.
            reinit = (self.rejected_in_row >= p.fault_after_cycles) & (flags == REJECT_JUMP)
            self.q[reinit] = z_q[reinit]
            self.qd[reinit] = z_qd[reinit]

    def _all_good(self, z_q: np.ndarray, z_qd: np.ndarray, p: FilterParameters) -> bool:
        """The common case in one pass: every reading finite, in range, believable (NaN fails every <=)."""
        t = self._tmp
        np.abs(self._innov_q, out=t)
        if not (t <= p.max_jump_rad).all():
            return False
        np.abs(z_qd, out=t)
        if not (t <= p.max_velocity_rad_s).all():
            return False
        return bool((z_q >= self._lo_m).all() and (z_q <= self._hi_m).all())

    def _update_good(self, z_qd: np.ndarray, tau_meas: np.ndarray) -> None:
        """Filter update with every reading accepted."""
        self.reject_flags[:] = 0
        self.valid[:] = True
        np.subtract(z_qd, self._qd_pred, out=self._innov_qd)
        K00, K01, K10, K11 = self.K
        t = self._tmp
        np.multiply(self._innov_q, K00, out=t)
        np.add(self._q_pred, t, out=self.q)
        np.multiply(self._innov_qd, K01, out=t)
        self.q += t
        np.multiply(self._innov_q, K10, out=t)
        np.add(self._qd_pred, t, out=self.qd)
        np.multiply(self._innov_qd, K11, out=t)
        self.qd += t
        if np.isfinite(tau_meas).all():
            self.tau[:] = tau_meas
        else:
            finite = np.isfinite(tau_meas)
            self.tau[finite] = tau_meas[finite]
        if self.fault or self.rejected_in_row.any():
            self.rejected_in_row[:] = 0
            self.fault = False


class ReferenceWristSensoryProcessing:
    """The wrist processing before it avoided the reduction wrappers (commit a22606c), verbatim."""

    def __init__(self, wrist: StrainGaugeWrist, window: int) -> None:
        self.wrist = wrist
        self.window = max(int(window), 1)
        self.buffer = np.zeros((self.window, 6))
        self.count = 0
        self.wrench = np.zeros(6)
        self._F = np.zeros(6)
        self.valid = False

    def process(self, gauges: np.ndarray) -> None:
        if not np.all(np.isfinite(gauges)):
            self.valid = False
            return
        self.wrist.wrench_from_gauges(gauges, out=self._F)
        self.buffer[self.count % self.window] = self._F
        self.count += 1
        n = min(self.count, self.window)
        np.sum(self.buffer[:n], axis=0, out=self.wrench)
        self.wrench /= n
        self.valid = True


DT = 0.001
CPR = 4096.0 * 4
GEARS = [62.6, -107.8, 53.7, 76.0, 71.9, 76.7]  # PUMA 560
COUPLING = np.eye(6)
COUPLING[5, 4] = 0.0139  # a coupled wrist: motor 5 also turns joint 6
LOWER = np.array([-2.8, -3.9, -0.9, -1.9, -1.7, -4.6])
UPPER = -LOWER
OUTPUTS = ("q", "qd", "tau", "q_raw", "valid", "reject_flags", "rejected_in_row")


def assert_same_state(new: JointSensoryProcessing, ref: ReferenceJointSensoryProcessing, step: int) -> None:
    for name in OUTPUTS:
        a, b = getattr(new, name), getattr(ref, name)
        assert np.array_equal(a, b, equal_nan=True), f"step {step}: {name} {a} != {b}"
    assert (new.fault, new.rejections_total) == (ref.fault, ref.rejections_total), f"step {step}"


def corrupted_run(steps: int, seed: int):
    """(counts, qd, tau, gap, event) per step: a smooth motion with measurement noise and, at random,
    every kind of bad reading SP must catch, missed samples, and a persistent offset (a moved arm)."""
    rng = np.random.default_rng(seed)
    tr = ActuatorTransmission(GEARS, COUPLING)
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
        counts = tr.joint_to_counts(qk, CPR).astype(float)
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
            counts[j] = tr.joint_to_counts(np.where(np.arange(6) == j, UPPER + 0.2, qk), CPR)[j]  # out of range
        elif event == 6:
            tau[j] = rng.choice([np.nan, np.inf, -np.inf])
        elif event == 7:
            gap = int(rng.integers(2, 5))  # SP missed samples
        yield counts, qdk, tau, gap


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joint_processing_gives_the_reference_numbers_bit_for_bit(seed: int) -> None:
    tr = ActuatorTransmission(GEARS, COUPLING)
    params = FilterParameters(fault_after_cycles=8)
    new = JointSensoryProcessing(DT, tr, CPR, LOWER, UPPER, params)
    ref = ReferenceJointSensoryProcessing(DT, tr, CPR, LOWER, UPPER, params)
    seen = 0  # every rejection reason flagged in the run
    faults = 0
    for k, (counts, qd, tau, gap) in enumerate(corrupted_run(3000, seed)):
        if k == 1500:  # the WM's request changes mid-run: other thresholds and no filter, then back
            other = FilterParameters(kind="none", max_jump_rad=0.2, max_velocity_rad_s=10.0, fault_after_cycles=5)
            new.set_parameters(other)
            ref.set_parameters(other)
        if k == 2000:
            new.set_parameters(params)
            ref.set_parameters(params)
        new.process(counts, qd, tau, gap)
        ref.process(counts, qd, tau, gap)
        assert_same_state(new, ref, k)
        seen |= int(np.bitwise_or.reduce(new.reject_flags))
        faults += new.fault
    # The run exercised what it is meant to: each rejection reason, and faults.
    for flag in (REJECT_NAN, REJECT_RANGE, REJECT_JUMP, REJECT_VELOCITY):
        assert seen & flag, flag
    assert faults > 0 and new.rejections_total > 100


def test_joint_processing_from_a_first_sample_with_a_dead_channel_matches_the_reference() -> None:
    tr = ActuatorTransmission(GEARS, COUPLING)
    new = JointSensoryProcessing(DT, tr, CPR, LOWER, UPPER, FilterParameters())
    ref = ReferenceJointSensoryProcessing(DT, tr, CPR, LOWER, UPPER, FilterParameters())
    for k, (counts, qd, tau, gap) in enumerate(corrupted_run(50, 3)):
        if k == 0:
            counts[4] = np.nan  # motor 5 drives joints 5 and 6
        new.process(counts, qd, tau, gap)
        ref.process(counts, qd, tau, gap)
        assert_same_state(new, ref, k)
        if k == 0:
            assert new.valid.tolist() == [True] * 4 + [False] * 2


def test_the_batched_gain_is_the_designed_one() -> None:
    tr = ActuatorTransmission(GEARS)
    params = FilterParameters()
    sp = JointSensoryProcessing(DT, tr, CPR, LOWER, UPPER, params)
    for i in (0, 3):
        std = abs(2 * np.pi / (CPR * GEARS[i])) / np.sqrt(12.0)
        K = design_steady_state_gain(DT, params, std)
        assert np.array_equal(sp.K[:, i], K.ravel())


def test_wrist_processing_gives_the_reference_numbers_bit_for_bit() -> None:
    wrist = StrainGaugeWrist(default_gauge_calibration(8, seed=7))
    new, ref = WristSensoryProcessing(wrist, 5), ReferenceWristSensoryProcessing(wrist, 5)
    rng = np.random.default_rng(4)
    invalid = 0
    for k in range(400):
        W = wrist.gauges_from_wrench(rng.normal(scale=10.0, size=6))
        if rng.integers(10) == 0:
            W[rng.integers(8)] = rng.choice([np.nan, np.inf])
        new.process(W)
        ref.process(W)
        assert new.valid == ref.valid, k
        assert np.array_equal(new.wrench, ref.wrench), k
        invalid += not new.valid
    assert 10 < invalid < 100
