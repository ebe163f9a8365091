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


class WristSensoryProcessing:
    """Strain gauges → wrench (F = R_w W) with temporal integration over a window of samples."""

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
