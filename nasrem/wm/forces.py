"""Forces and moments: frame transforms, joint torques and the strain-gauge wrist sensor (NIST TN 1258 §3,
§4.1.3).

Wrenches are ordered ``[f; m]``: force [N] then moment [N m], both expressed in the axes of one frame
and the moment taken about that frame's origin, matching the twists ``[v; ω]`` of
:mod:`nasrem.wm.representations` so that fᵀv + mᵀω is the power [W].

- :func:`transform_wrench` re-expresses a wrench sensed in frame B in frame A (the note's
  ^A F = (^A_B J)ᵀ ^B F, with ^A_B J the 6x6 map of twists in A to twists in B, i.e. ``adjoint(T_b_a)``);
- :func:`joint_torque_from_wrench` is τ = Jᵀ F;
- :class:`StrainGaugeWrist` is the note's sensor model F = R_w W, W the K gauge readings.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from nasrem.description.sensors import WristSensorSheet
from nasrem.errors import ConfigError
from nasrem.wm.representations import FloatArray, adjoint

__all__ = [
    "StrainGaugeWrist",
    "default_gauge_calibration",
    "joint_torque_from_wrench",
    "transform_wrench",
    "wrench_from_point_force",
    "wrench_transform_matrix",
]

_MAX_CALIBRATION_CONDITION = 1e8


def transform_wrench(T_a_b: npt.ArrayLike, wrench_b: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Wrench [f; m] about B's origin in B's axes → the same wrench about A's origin in A's axes.

    f_a = R f_b, m_a = R m_b + p × (R f_b), with (R, p) = ``T_a_b`` (B's pose in A). Equal to
    ``wrench_transform_matrix(T_a_b) @ wrench_b`` and to ``adjoint(T_b_a).T @ wrench_b``.
    ``out`` (6,) may not alias ``wrench_b``.
    """
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz), _ = np.asarray(T_a_b, dtype=np.float64).tolist()
    fx, fy, fz, mx, my, mz = np.asarray(wrench_b, dtype=np.float64).tolist()
    gx = r00 * fx + r01 * fy + r02 * fz
    gy = r10 * fx + r11 * fy + r12 * fz
    gz = r20 * fx + r21 * fy + r22 * fz
    w = np.empty(6) if out is None else out
    w[...] = (
        gx,
        gy,
        gz,
        r00 * mx + r01 * my + r02 * mz + py * gz - pz * gy,
        r10 * mx + r11 * my + r12 * mz + pz * gx - px * gz,
        r20 * mx + r21 * my + r22 * mz + px * gy - py * gx,
    )
    return w


def wrench_transform_matrix(T_a_b: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """6x6 map of wrenches [f; m] from B to A: [[R, 0], [[p]× R, R]] = adjoint(T_b_a)ᵀ = adjoint(T_a_b)⁻ᵀ.

    This is the note's (^A_B J)ᵀ with ^A_B J = ``adjoint(T_b_a)``, the map taking a twist of a rigid body
    at A (in A's axes) to the same motion at B (in B's axes); the wrench map is its transpose because
    the power fᵀv + mᵀω does not depend on the frame.
    """
    X = adjoint(T_a_b, out=out)  # [[R, [p]× R], [0, R]]
    X[3:, :3] = X[:3, 3:]
    X[:3, 3:] = 0.0
    return X


def wrench_from_point_force(point: npt.ArrayLike, force: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Wrench [f; r × f] about a frame's origin of a force f [N] applied at the point r [m] (same frame)."""
    rx, ry, rz = np.asarray(point, dtype=np.float64).tolist()
    fx, fy, fz = np.asarray(force, dtype=np.float64).tolist()
    w = np.empty(6) if out is None else out
    w[...] = (fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx)
    return w


def joint_torque_from_wrench(J: npt.ArrayLike, wrench: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Joint torques τ = Jᵀ F [N m, or N for prismatic joints] equivalent to the wrench F at the tool.

    J is the (6, N) Jacobian with rows [v; ω] (linear velocity of the point the wrench is taken about,
    angular velocity, both in the axes the wrench is expressed in); F is [f; m] in the same frame.
    """
    return np.matmul(np.asarray(J).T, wrench, out=out)


def default_gauge_calibration(
    k: int = 8,
    seed: int | None = None,
    radius_m: float = 0.05,
) -> FloatArray:
    """A (6, k) calibration matrix R_w of a spoked ("Maltese cross") strain-gauge wrist, F = R_w W.

    The sensor of :meth:`nasrem.description.sensors.WristSensorSheet.manufactured` (k/2 spokes in the
    sensor's x-y plane at ``radius_m``, an axial and a tangential gauge on each; perturbed as
    manufactured for an int ``seed``, ideal for None): column i is [n_i; r_i × n_i] / gain_i (units: 1
    in the force rows, m in the moment rows). The matrix has full row rank 6 for every even k ≥ 6; the
    ideal cross has condition number √2 / radius_m (28 at 5 cm: the force and moment rows differ in
    units by metres).

    Raises:
        ConfigError: ``k`` odd or below 6, or ``radius_m`` not positive.
    """
    if k < 6 or k % 2:
        raise ConfigError("k", f"the spoked wrist needs an even number of gauges >= 6, got {k}")
    if not radius_m > 0.0:
        raise ConfigError("radius_m", f"must be positive, got {radius_m}")
    return WristSensorSheet.manufactured(k, radius_m, seed).calibration_matrix()


class StrainGaugeWrist:
    """The note's wrist force sensor model F = R_w (W - offsets) (§3).

    Args:
        calibration: (6, K) force calibration matrix R_w, K ≥ 6 gauges, full row rank (condition number
            below 1e8). Its rows give [f; m] in the sensor frame [N, N m] per gauge unit.
        offsets: (K,) gauge readings at zero load (bias); ``None`` for zeros.

    Raises:
        ConfigError: wrong shapes, non-finite values, or a rank-deficient calibration.

    For K > 6 the inverse model :meth:`gauges_from_wrench` is the minimum-norm reading
    R_w⁺ F + offsets (the pseudoinverse), which is what a simulator needs to synthesise readings; the
    wrench recovered from it is exact. Reading noise n maps to a wrench error R_w n (covariance
    R_w Σ_W R_wᵀ).
    """

    def __init__(self, calibration: npt.ArrayLike, offsets: npt.ArrayLike | None = None) -> None:
        R_w = np.array(calibration, dtype=np.float64)
        if R_w.ndim != 2 or R_w.shape[0] != 6 or R_w.shape[1] < 6:
            raise ConfigError("calibration", f"expected a (6, K) matrix with K >= 6 gauges, got shape {R_w.shape}")
        if not np.all(np.isfinite(R_w)):
            raise ConfigError("calibration", "contains a non-finite value")
        cond = np.linalg.cond(R_w)
        if not cond < _MAX_CALIBRATION_CONDITION:
            raise ConfigError("calibration", f"does not have full row rank 6 (condition number {cond:.3g})")
        k = R_w.shape[1]
        W0 = np.zeros(k) if offsets is None else np.array(offsets, dtype=np.float64)
        if W0.shape != (k,):
            raise ConfigError("offsets", f"expected shape ({k},) for {k} gauges, got {W0.shape}")
        if not np.all(np.isfinite(W0)):
            raise ConfigError("offsets", "contains a non-finite value")
        self._R_w = R_w
        self._R_pinv = np.ascontiguousarray(np.linalg.pinv(R_w))
        self._offsets = W0
        self._W = np.empty(k)
        for a in (self._R_w, self._R_pinv, self._offsets):
            a.flags.writeable = False

    @property
    def n_gauges(self) -> int:
        """Number of gauges K."""
        return int(self._R_w.shape[1])

    @property
    def calibration(self) -> FloatArray:
        """(6, K) R_w, read-only."""
        return self._R_w

    @property
    def offsets(self) -> FloatArray:
        """(K,) zero-load readings, read-only."""
        return self._offsets

    def wrench_from_gauges(self, W: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Wrench [f; m] in the sensor frame [N, N m] from the K gauge readings: R_w (W - offsets)."""
        np.subtract(W, self._offsets, out=self._W)
        return self.wrench_from_deviation(self._W, out)

    def wrench_from_deviation(self, D: np.ndarray, out: FloatArray | None = None) -> FloatArray:
        """The same from readings already less their offsets, D = W - offsets (K,): R_w D [N, N m]."""
        return np.dot(self._R_w, D, out=out)

    def gauges_from_wrench(self, F: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Gauge readings that the wrench F [f; m] produces: R_w⁺ F + offsets (minimum norm for K > 6)."""
        W = np.matmul(self._R_pinv, F, out=out)
        W += self._offsets
        return W
