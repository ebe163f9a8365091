"""Level-1 Sensory Processing of manipulator readings (NIST TN 1258 §2.1, §3, fig. 4).

The sub-modules of fig. 4, for a manipulator:

- **comparators**: each joint reading is compared with the world model's prediction and thresholds
  (the prediction is the filter's one-step-ahead state; thresholds come with the WM's request): a
  reading that is NaN/inf, beyond the joint limits by more than a margin, faster than the velocity
  limit, or that jumps from the prediction by more than ``max_jump_rad`` is rejected: flagged in the
  validity mask and not passed on as good (the prediction stands in for it). Rejections in a row beyond
  ``fault_after_cycles`` turn the joint's status into a fault.
- **filtering**: a Kalman filter per joint on the state [θ, θ̇] (constant-velocity model with white
  acceleration, both θ from the encoders and θ̇ measured). Its steady-state gains are designed once per
  WM request, for every gap between processed samples up to :data:`MAX_GAP_S` (in servo periods)
  (the discrete algebraic Riccati equation of the filter at that sample period, solved by doubling for
  all joints and gaps at once, with filterpy's noise model), and applied to all joints with a few
  vector operations per servo cycle. A sample after a gap of g periods is predicted over g periods and
  updated with the gain designed for g periods: the one-period gain over a longer gap over-corrects
  the velocity (with fine encoders K10 ≈ 1/dt, so the velocity error is multiplied by ≈ 1 - g each
  gap: a starved SP diverged). After a longer gap, or at the first sample, the readings are taken as
  read (the state restarts from them; the comparators other than the jump still apply).
- **temporal integration** (wrist only): a moving average of the strain-gauge wrench over a window.
- detection and spatial integration are null for joint readings (§2.1).

The classes here hold no process code: :mod:`nasrem.sp.sp_node` runs them on the global data system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from filterpy.common import Q_discrete_white_noise

from nasrem.config.sections import SPConfig
from nasrem.sp.kernels import joint_good_sample
from nasrem.wm.actuators import ActuatorTransmission
from nasrem.wm.forces import StrainGaugeWrist

# Rejection reasons (bit flags, per joint).
REJECT_NAN = 1
REJECT_RANGE = 2
REJECT_JUMP = 4
REJECT_VELOCITY = 8


@dataclass(frozen=True)
class FilterParameters:
    """What WM requests of SP for the joints (§2.1): filter kind and noise model, comparator thresholds."""

    kind: str = "kalman"  # or "none"
    position_std_rad: float | None = None  # None: the encoders' quantisation noise, step / √12
    velocity_std_rad_s: float = 0.004
    accel_std_rad_s2: float = 200.0
    max_jump_rad: float = 0.05
    limit_margin_rad: float = 0.1
    max_velocity_rad_s: float = 20.0
    fault_after_cycles: int = 20

    @classmethod
    def from_config(cls, sp: SPConfig) -> FilterParameters:
        """The joints' part of the ``sp`` section."""
        f, c = sp.filter, sp.comparator
        return cls(
            f.kind,
            f.position_std_rad,
            f.velocity_std_rad_s,
            f.accel_std_rad_s2,
            c.max_jump_rad,
            c.limit_margin_rad,
            c.max_velocity_rad_s,
            c.fault_after_cycles,
        )


#: The longest gap between processed samples [s] the filter predicts over (64 periods at 1 kHz); after
#: a longer one (SP paused, or starved) the next readings are taken as read. (A prediction over longer
#: is no check of a reading, and the steady-state design loses its digits there.)
MAX_GAP_S = 0.064


def steady_state_gains(dts: np.ndarray, params: FilterParameters, position_stds: np.ndarray) -> np.ndarray:
    """The 2x2 steady-state Kalman gains K[i, j] for state [θ, θ̇] measured as [θ, θ̇] (H = I), for sample
    period ``dts[i]`` [s] and position noise ``position_stds[j]`` [rad].

    Each is K = P (P + R)⁻¹ with P the prior covariance solving P = F P Fᵀ - F P (P + R)⁻¹ P Fᵀ + Q,
    F = [1 dt; 0 1], Q filterpy's piecewise white acceleration of variance σ_a², R = diag(σ_θ², σ_θ̇²).
    Solved for all (dt, σ_θ) at once by the structure-preserving doubling algorithm (Chu, Fan & Lin
    2005): quadratic convergence, where the Riccati recursion itself (filterpy's predict/update) takes
    up to 10⁵ steps for a slow filter, and no Schur reordering, which fails for the encoders' tiny σ_θ.
    """
    dts = np.asarray(dts, dtype=float)
    stds = np.asarray(position_stds, dtype=float)
    m, n = len(dts), len(stds)
    # Solved in the scaled state x' = S x, S = diag(1/σ_θ, 1/σ_θ̇), where R' = I: with R itself (σ_θ ~
    # 1e-7 rad) R⁻¹ and Q differ by 20 orders of magnitude and the doubling loses digits.
    s_q, s_v = 1.0 / stds, 1.0 / params.velocity_std_rad_s  # [n], scalar
    Q = np.array([Q_discrete_white_noise(dim=2, dt=float(dt), var=params.accel_std_rad_s2**2) for dt in dts])
    scale = np.empty((n, 2, 2))  # S_i S_j per entry
    scale[:, 0, 0] = s_q * s_q
    scale[:, 0, 1] = scale[:, 1, 0] = s_q * s_v
    scale[:, 1, 1] = s_v * s_v
    F = np.zeros((m, n, 2, 2))
    F[..., 0, 0] = F[..., 1, 1] = 1.0
    F[..., 0, 1] = dts[:, None] * (s_q / s_v)[None, :]  # S F S⁻¹
    H = Q[:, None] * scale[None]  # S Q S
    A = np.swapaxes(F, 2, 3).copy()
    G = np.broadcast_to(np.eye(2), (m, n, 2, 2)).copy()  # R'⁻¹
    eye = np.eye(2)
    for _ in range(200):
        W = np.linalg.inv(eye + G @ H)
        At = np.swapaxes(A, 2, 3)
        A, G, H_next = A @ W @ A, G + A @ W @ G @ At, H + At @ H @ W @ A
        done = bool(np.all(np.abs(H_next - H) <= 1e-14 * np.abs(H_next)))
        H = 0.5 * (H_next + np.swapaxes(H_next, 2, 3))
        if done:
            # K = P (P + R)⁻¹ = S⁻¹ P' (P' + I)⁻¹ S
            K_scaled = H @ np.linalg.inv(H + eye)
            K = K_scaled.copy()
            K[..., 0, 1] *= (s_v / s_q)[None, :]
            K[..., 1, 0] *= (s_q / s_v)[None, :]
            return K
    raise ValueError(f"the filter design did not converge for {params}")


class JointSensoryProcessing:
    """Comparators + steady-state Kalman filter for N joints, preallocated.

    ``process(counts, qd_meas, tau_meas)`` fills ``q`` [rad], ``qd`` [rad/s], ``tau`` [N m], the per-joint
    ``valid`` mask and ``reject_flags``, and ``fault`` (a joint rejected ``fault_after_cycles`` in a row).

    All joints share the filter's structure, so the state is one 2xN array x = [θ; θ̇] (``q`` and ``qd``
    are its rows) and a cycle is a few whole-array operations, whatever N:

    - prediction x⁻ = [θ + θ̇ dt; θ̇], innovation ν = [z_θ; z_θ̇] - x⁻ (one subtraction for both rows);
    - the common case, every reading believable, is one pair of comparisons of the stacked readings
      [ν_θ; z_θ; z_θ̇; τ] against stacked bounds (|ν_θ| ≤ max jump, the limits with their margin,
      |z_θ̇| ≤ max speed, τ finite), which NaN fails like any bound;
    - the update x = (x⁻ + K_:0 ν_θ) + K_:1 ν_θ̇ with K's columns as 2xN arrays (the same operations, in
      the same order, as joint by joint with the 2x2 gain: the same numbers to the bit).

    Only a suspect reading (or the first one) takes the per-reason comparators and the fault bookkeeping.
    The common case runs as one compiled kernel over the same arrays (:mod:`nasrem.sp.kernels`); the
    numpy operations above remain the per-reason path's.
    """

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
        #: The longest gap [periods] predicted over (MAX_GAP_S).
        self.max_gap = max(1, int(MAX_GAP_S / dt + 1e-9))
        self.n = n = len(lower)
        self.transmission = transmission
        self.cpr = float(counts_per_rev)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.x = np.zeros((2, n))  # the filter state [θ; θ̇]
        self.q, self.qd = self.x[0], self.x[1]
        self.tau = np.zeros(n)
        # The readings and innovations, laid out so that one comparison covers every check (rows 0-3)
        # and one subtraction gives both innovations (rows 0 and 4 from rows 1-2):
        #   0 ν_θ = z_θ - θ⁻,  1 z_θ (q_raw),  2 z_θ̇,  3 τ,  4 ν_θ̇ = z_θ̇ - θ̇⁻
        self._readings = np.zeros((5, n))
        self._checked = self._readings[:4]
        self._measured = self._readings[1:3]
        self._innov = self._readings[::4]
        self._innov_q, self.q_raw, self._z_qd, self._tau_meas, self._innov_qd = self._readings
        self._x_pred = np.zeros((2, n))
        self._q_pred, self._qd_pred = self._x_pred
        self._low = np.zeros((4, n))
        self._high = np.zeros((4, n))
        self._in_bounds = np.zeros((2, 4, n), dtype=bool)  # above the low bound; below the high bound
        self._in_low, self._in_high = self._in_bounds
        self._tmp = np.zeros((2, n))
        self.valid = np.zeros(n, dtype=bool)
        self.reject_flags = np.zeros(n, dtype=np.uint8)
        self.rejected_in_row = np.zeros(n, dtype=np.int64)
        self.rejections_total = 0
        self.fault = False
        self.initialised = False
        # False after a suspect reading: valid, reject_flags, rejected_in_row and fault need resetting
        # by the next all-good one (then left alone while readings stay good).
        self._clean = False
        self._bad = np.zeros(n, dtype=bool)
        self._bad_v = np.zeros(n, dtype=bool)
        self._counts_finite = np.zeros(n, dtype=bool)
        self._designs: dict[tuple[str, float | None, float, float], Any] = {}
        self._K = transmission.matrix
        self._motor = np.zeros(n)
        self.set_parameters(params)
        # The kernel compiled (or loaded from its cache) now, for these arrays' types, not in a cycle;
        # on the zero state the call leaves it zero.
        zeros = np.zeros(n)
        self._good_sample(zeros, zeros, zeros, dt)

    def set_parameters(self, params: FilterParameters) -> None:
        """Apply a new WM request (outside the cycle's hot path: it designs the gain unless prepared)."""
        self.params = params
        self._lo_m = self.lower - params.limit_margin_rad
        self._hi_m = self.upper + params.limit_margin_rad
        # The bounds of the stacked readings [ν_θ; z_θ; z_θ̇; τ]; -max ≤ τ ≤ max says τ is finite.
        big = np.finfo(float).max
        self._low[0], self._high[0] = -params.max_jump_rad, params.max_jump_rad
        self._low[1], self._high[1] = self._lo_m, self._hi_m
        self._low[2], self._high[2] = -params.max_velocity_rad_s, params.max_velocity_rad_s
        self._low[3], self._high[3] = -big, big
        #: Rows K00, K01, K10, K11 of each joint's 2x2 gain, per gap - 1 (K_by_gap[0]: one period).
        self.K_by_gap, self._gains_q, self._gains_qd = self.prepare(params)
        self.K = self.K_by_gap[0]
        self._use_gap(1)

    def prepare(self, params: FilterParameters) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """The gains of ``params``' filter design, designed once and kept: a design takes milliseconds, so
        settings World Modeling switches between at run time (``sp.retune``) are prepared at start and
        applied within a servo cycle. Returns K by gap and what ν_θ and ν_θ̇ add to [θ; θ̇], by gap."""
        design = (params.kind, params.position_std_rad, params.velocity_std_rad_s, params.accel_std_rad_s2)
        if design not in self._designs:
            # Per-joint gains (the encoder resolution differs per joint: gear ratios), per gap [periods].
            if params.position_std_rad is None:
                stds = np.abs(2 * np.pi / (self.cpr * self.transmission.gear_ratios)) / np.sqrt(12.0)
            else:
                stds = np.full(self.n, params.position_std_rad)
            gaps = np.arange(1, self.max_gap + 1)
            if params.kind == "kalman":
                K = steady_state_gains(gaps * self.dt, params, stds)  # [gap - 1, joint, 2, 2]
            else:
                K = np.broadcast_to(np.eye(2), (len(gaps), self.n, 2, 2))
            K_by_gap = np.ascontiguousarray(K.reshape(len(gaps), self.n, 4).transpose(0, 2, 1))
            # What ν_θ adds to [θ; θ̇] ([K00; K10]) and what ν_θ̇ adds ([K01; K11]), per gap - 1.
            gains_q = [np.ascontiguousarray(k[[0, 2]]) for k in K_by_gap]
            gains_qd = [np.ascontiguousarray(k[[1, 3]]) for k in K_by_gap]
            self._designs[design] = (K_by_gap, gains_q, gains_qd)
        return self._designs[design]

    def _use_gap(self, gap: int) -> None:
        """The gains for a sample ``gap`` periods after the last processed one (no copy: references)."""
        self._gain_gap = gap
        self._gain_q = self._gains_q[gap - 1]
        self._gain_qd = self._gains_qd[gap - 1]

    def process(self, counts: np.ndarray, qd_meas: np.ndarray, tau_meas: np.ndarray, gap: int = 1) -> None:
        """One sample; ``gap`` is the number of servo periods since the last processed one (> 1 when SP
        missed or skipped samples: the prediction then spans the whole gap, with that gap's gain; beyond
        :attr:`max_gap` periods (:data:`MAX_GAP_S`) the readings are taken as read)."""
        gap = max(gap, 1)
        if gap > self.max_gap:
            self.initialised = False
        elif gap != self._gain_gap:
            self._use_gap(gap)
        dt = self.dt * gap
        # Every reading good, the common case: conversion, prediction, checks and update in one kernel.
        if not self.initialised or not self._good_sample(counts, qd_meas, tau_meas, dt):
            self._z_qd[:] = qd_meas
            self._tau_meas[:] = tau_meas
            np.isfinite(counts, out=self._counts_finite)
            self._process_suspect(counts, dt)  # a dead channel, a suspect reading, or the first sample
            return
        if not self._clean:
            self._mark_clean()

    def _mark_clean(self) -> None:
        """Every reading good after a suspect one: the flags, counts in a row and fault cleared (once)."""
        self.reject_flags[:] = 0
        self.valid[:] = True
        self.rejected_in_row[:] = 0
        self.fault = False
        self._clean = True

    def _good_sample(self, counts: np.ndarray, qd_meas: np.ndarray, tau_meas: np.ndarray, dt: float) -> bool:
        """:func:`~nasrem.sp.kernels.joint_good_sample` on this processing's arrays: the readings, the
        prediction and, when every reading is believable, the updated state and torque (True)."""
        return bool(
            joint_good_sample(
                counts, qd_meas, tau_meas, self._K, self.cpr, dt, self.x, self._readings, self._x_pred,
                self._low, self._high, self._gain_q, self._gain_qd, self.tau, self._motor,
            )
        )  # fmt: skip

    def _predict_and_check(self, dt: float) -> bool:
        """The WM's prediction (for the comparators) and the innovations; True when every reading is
        finite, in range and believable."""
        x_pred, q_pred = self._x_pred, self._q_pred
        np.multiply(self.qd, dt, out=q_pred)
        q_pred += self.q
        self._qd_pred[:] = self.qd
        np.subtract(self._measured, x_pred, out=self._innov)
        checked = self._checked
        np.greater_equal(checked, self._low, out=self._in_low)
        np.less_equal(checked, self._high, out=self._in_high)
        return np.count_nonzero(self._in_bounds) == self._in_bounds.size

    def _update(self) -> None:
        """x = (x⁻ + [K00; K10] ν_θ) + [K01; K11] ν_θ̇."""
        t, x = self._tmp, self.x
        np.multiply(self._innov_q, self._gain_q, out=t)
        np.add(self._x_pred, t, out=x)
        np.multiply(self._innov_qd, self._gain_qd, out=t)
        np.add(x, t, out=x)

    def _process_suspect(self, counts: np.ndarray, dt: float) -> None:
        """The first sample, or some reading is suspect: flag each one, update where it is good."""
        self._clean = False
        p = self.params
        z_q, z_qd, tau_meas = self.q_raw, self._z_qd, self._tau_meas
        if self._counts_finite.all():
            self.transmission.counts_to_joint(counts, self.cpr, out=z_q)
        else:
            # A dead channel (NaN) taints only the joints its motor drives, not every joint through
            # the matrix product (0 · NaN = NaN).
            dead = ~self._counts_finite
            self.transmission.counts_to_joint(np.where(dead, 0.0, counts), self.cpr, out=z_q)
            z_q[(self.transmission.matrix[:, dead] != 0.0).any(axis=1)] = np.nan
        if not self.initialised:  # the state starts at the readings: no time has passed since
            self.q[:] = np.where(np.isfinite(z_q), z_q, 0.0)
            self.qd[:] = np.where(np.isfinite(z_qd), z_qd, 0.0)
            self.initialised = True
            dt = 0.0
        if self._predict_and_check(dt):
            self._update()
            self.tau[:] = tau_meas
            self.reject_flags[:] = 0
            self.valid[:] = True
            self.rejected_in_row[:] = 0
            self.fault = False
            self._clean = True
            return
        # Comparators (some reading is suspect; flag each one).
        flags = self.reject_flags
        flags[:] = 0
        bad = self._bad
        np.logical_not(np.isfinite(z_q), out=bad)
        flags[bad] |= REJECT_NAN
        np.logical_not(np.isfinite(z_qd), out=self._bad_v)
        flags[self._bad_v] |= REJECT_NAN
        with np.errstate(invalid="ignore"):
            flags[(z_q < self._lo_m) | (z_q > self._hi_m)] |= REJECT_RANGE
            flags[np.abs(self._innov_q) > p.max_jump_rad] |= REJECT_JUMP
            flags[np.abs(z_qd) > p.max_velocity_rad_s] |= REJECT_VELOCITY
        np.not_equal(flags, 0, out=bad)
        np.logical_not(bad, out=self.valid)
        # Filter update where the reading is good; the prediction stands in where it is not.
        self._innov_q[bad] = 0.0
        self._innov_qd[bad] = 0.0
        self._update()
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


class WristSensoryProcessing:
    """Strain gauges → wrench (F = R_w W) with temporal integration over a window of samples, and a
    comparator on the gauges' consistency.

    With more gauges K than the wrench's six components, a sound reading (less its offsets) lies, up to
    the sensor's manufacturing spread and noise, in the six-dimensional space the calibration R_w
    spans (range R_wᵀ); a gauge that fails (stuck, open, drifting) leaves a residual outside it. A
    reading whose residual ‖(I - R_w⁺ R_w)(W - W_0)‖ exceeds ``max_residual`` ‖W - W_0‖ + ``residual_floor``
    is rejected like a non-finite one (the note's comparators, §2.1, applied to the wrist).
    """

    def __init__(
        self, wrist: StrainGaugeWrist, window: int, max_residual: float = 0.1, residual_floor: float = 0.05
    ) -> None:
        self.wrist = wrist
        self.window = max(int(window), 1)
        self.buffer = np.zeros((self.window, 6))
        self._rows = list(self.buffer)  # views of the buffer's rows, one per slot
        self._filled = [self.buffer[:k] for k in range(self.window + 1)]  # the first k slots
        self.count = 0
        self.wrench = np.zeros(6)
        self._finite = np.zeros(wrist.n_gauges, dtype=bool)
        self.valid = False
        R = wrist.calibration
        self._residual_map = np.ascontiguousarray(np.eye(R.shape[1]) - np.linalg.pinv(R) @ R)
        self.max_residual = float(max_residual)
        self.residual_floor = float(residual_floor)
        self._d = np.zeros(R.shape[1])
        self._r = np.zeros(R.shape[1])
        #: Readings rejected as inconsistent (a gauge out of line with the others) since the start.
        self.inconsistent = 0

    def process(self, gauges: np.ndarray) -> None:
        """One reading of the gauges [sensor units]; ``wrench`` [N, N m] is the mean of the last
        ``window`` good ones; a non-finite or inconsistent reading leaves it and sets ``valid`` False."""
        np.isfinite(gauges, out=self._finite)
        if np.count_nonzero(self._finite) != self._finite.size:
            self.valid = False
            return
        r, d = self._r, self._d
        np.subtract(gauges, self.wrist.offsets, out=d)
        np.dot(self._residual_map, d, out=r)
        # ‖r‖ > k ‖d‖ + floor, the norms as √(x·x): np.linalg.norm's Python wrapper costs µs here
        if math.sqrt(np.dot(r, r)) > self.max_residual * math.sqrt(np.dot(d, d)) + self.residual_floor:
            self.inconsistent += 1
            self.valid = False
            return
        self.wrist.wrench_from_deviation(d, out=self._rows[self.count % self.window])  # (d = W - W_0, above)
        self.count += 1
        n = min(self.count, self.window)
        np.add.reduce(self._filled[n], axis=0, out=self.wrench)
        self.wrench /= n
        self.valid = True
