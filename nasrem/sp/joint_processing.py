"""Level-1 Sensory Processing of manipulator readings (NIST TN 1258 §2.1, §3, fig. 4).

The sub-modules of fig. 4, for a manipulator:

- **comparators**: each joint reading is compared with the world model's prediction and thresholds
  (the prediction is the filter's one-step-ahead state; thresholds come with the WM's request): a
  reading that is NaN/inf, beyond the joint limits by more than a margin, faster than the velocity
  limit, or that jumps from the prediction by more than ``max_jump_rad`` is rejected: flagged in the
  validity mask and not passed on as good (the prediction stands in for it). Rejections in a row beyond
  ``fault_after_cycles`` turn the joint's status into a fault.
- **filtering**: a Kalman filter per joint on the state [θ, θ̇] (constant-velocity model with white
  acceleration, both θ from the encoders and θ̇ measured). Its steady-state gain is designed once with
  filterpy (iterating the Riccati recursion of ``filterpy.kalman.KalmanFilter`` to convergence) and
  applied to all joints with a few vector operations per servo cycle.
- **temporal integration** (wrist only): a moving average of the strain-gauge wrench over a window.
- detection and spatial integration are null for joint readings (§2.1).

The classes here hold no process code: :mod:`nasrem.sp.sp_node` runs them on the global data system.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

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
    def from_config(cls, sp_cfg: dict) -> FilterParameters:
        f, c = sp_cfg["filter"], sp_cfg["comparator"]
        return cls(
            f["kind"],
            f["position_std_rad"],
            f["velocity_std_rad_s"],
            f["accel_std_rad_s2"],
            c["max_jump_rad"],
            c["limit_margin_rad"],
            c["max_velocity_rad_s"],
            c["fault_after_cycles"],
        )


def design_steady_state_gain(
    dt: float, params: FilterParameters, position_std_rad: float, max_iter: int = 100000
) -> np.ndarray:
    """The 2x2 steady-state Kalman gain for state [θ, θ̇] measured as [θ, θ̇], designed with filterpy."""
    kf = KalmanFilter(dim_x=2, dim_z=2)
    kf.F = np.array([[1.0, dt], [0.0, 1.0]])
    kf.H = np.eye(2)
    kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=params.accel_std_rad_s2**2)
    kf.R = np.diag([position_std_rad**2, params.velocity_std_rad_s**2])
    kf.P = np.eye(2)
    z = np.zeros(2)
    K_prev = np.zeros((2, 2))
    for _ in range(max_iter):
        kf.predict()
        kf.update(z)
        if np.allclose(kf.K, K_prev, rtol=1e-12, atol=1e-15):
            break
        K_prev = kf.K.copy()
    return np.array(kf.K)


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
        self._gain_q = np.zeros((2, n))  # [K00; K10]: what ν_θ adds to [θ; θ̇]
        self._gain_qd = np.zeros((2, n))  # [K01; K11]: what ν_θ̇ adds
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
        self.set_parameters(params)

    def set_parameters(self, params: FilterParameters) -> None:
        """Apply a new WM request (outside the cycle's hot path: it designs the gain)."""
        self.params = params
        self._lo_m = self.lower - params.limit_margin_rad
        self._hi_m = self.upper + params.limit_margin_rad
        # The bounds of the stacked readings [ν_θ; z_θ; z_θ̇; τ]; -max ≤ τ ≤ max says τ is finite.
        big = np.finfo(float).max
        self._low[0], self._high[0] = -params.max_jump_rad, params.max_jump_rad
        self._low[1], self._high[1] = self._lo_m, self._hi_m
        self._low[2], self._high[2] = -params.max_velocity_rad_s, params.max_velocity_rad_s
        self._low[3], self._high[3] = -big, big
        # Per-joint gains: the encoder resolution differs per joint (gear ratios).
        self.K = np.zeros((4, self.n))  # rows K00, K01, K10, K11 of each joint's 2x2 gain
        for i in range(self.n):
            std = params.position_std_rad
            if std is None:
                step = abs(2 * np.pi / (self.cpr * self.transmission.gear_ratios[i]))
                std = step / np.sqrt(12.0)
            K = design_steady_state_gain(self.dt, params, std) if params.kind == "kalman" else np.eye(2)
            self.K[:, i] = K.ravel()
        self._gain_q[:] = self.K[[0, 2]]
        self._gain_qd[:] = self.K[[1, 3]]

    def process(self, counts: np.ndarray, qd_meas: np.ndarray, tau_meas: np.ndarray, gap: int = 1) -> None:
        """One sample; ``gap`` is the number of servo periods since the last processed one (> 1 when SP
        missed samples: the prediction then spans the whole gap)."""
        dt = self.dt * max(gap, 1)
        self._z_qd[:] = qd_meas
        self._tau_meas[:] = tau_meas
        finite = self._counts_finite
        np.isfinite(counts, out=finite)
        if np.count_nonzero(finite) != self.n or not self.initialised:  # a dead channel, or the first sample
            self._process_suspect(counts, dt)
            return
        self.transmission.counts_to_joint(counts, self.cpr, out=self.q_raw)
        if not self._predict_and_check(dt):
            self._process_suspect(counts, dt)
            return
        self._update()
        self.tau[:] = self._tau_meas
        if not self._clean:
            self.reject_flags[:] = 0
            self.valid[:] = True
            self.rejected_in_row[:] = 0
            self.fault = False
            self._clean = True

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
        if not self.initialised:
            self.q[:] = np.where(np.isfinite(z_q), z_q, 0.0)
            self.qd[:] = np.where(np.isfinite(z_qd), z_qd, 0.0)
            self.initialised = True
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
    """Strain gauges → wrench (F = R_w W) with temporal integration over a window of samples."""

    def __init__(self, wrist: StrainGaugeWrist, window: int) -> None:
        self.wrist = wrist
        self.window = max(int(window), 1)
        self.buffer = np.zeros((self.window, 6))
        self._rows = list(self.buffer)  # views of the buffer's rows, one per slot
        self._filled = [self.buffer[:k] for k in range(self.window + 1)]  # the first k slots
        self.count = 0
        self.wrench = np.zeros(6)
        self._finite = np.zeros(wrist.n_gauges, dtype=bool)
        self.valid = False

    def process(self, gauges: np.ndarray) -> None:
        """One reading of the gauges [sensor units]; ``wrench`` [N, N m] is the mean of the last
        ``window`` good ones; a non-finite reading leaves it and sets ``valid`` False."""
        np.isfinite(gauges, out=self._finite)
        if np.count_nonzero(self._finite) != self._finite.size:
            self.valid = False
            return
        self.wrist.wrench_from_gauges(gauges, out=self._rows[self.count % self.window])
        self.count += 1
        n = min(self.count, self.window)
        np.add.reduce(self._filled[n], axis=0, out=self.wrench)
        self.wrench /= n
        self.valid = True
