"""Representations of position and orientation (NIST TN 1258 §4.1.1 and §5.1).

The note lists the ways a world model can describe where a frame is and how it is turned: 3x3 rotation
matrices inside 4x4 homogeneous transforms, roll-pitch-yaw and Euler angles, the equivalent angle-axis,
quaternions "as an operator", and screw coordinates (Chasles' theorem, [ROT84]). This module holds each
of them and the conversions between them, as plain numpy functions that are cheap enough for the 1 kHz
servo cycle.

Conventions (shared by the whole of :mod:`nasrem.wm`):

- Angles are in radians, lengths in metres.
- ``R_a_b`` (3x3) maps coordinates in frame b to coordinates in frame a: its columns are b's axes
  written in a. ``Rot(x, angle)`` is the active rotation about x, ``rotx(angle)``.
- ``T_a_b`` (4x4) = [[R_a_b, p_a_b], [0, 0, 0, 1]], with ``p_a_b`` the origin of b in a [m].
- Roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll), rotations about the fixed axes x, then y, then z
  (the note's "Rotation(z, α) Rotation(y, β) Rotation(x, γ)" with α = yaw, β = pitch, γ = roll; the
  same as Pinocchio's ``pin.rpy.rpyToMatrix`` and the project's robot descriptions).
- Quaternions are stored **(w, x, y, z)**, scalar first, as the note writes q = s + ix + jy + kz, with
  the Hamilton product. (Pinocchio's ``Quaternion.coeffs()`` and scipy's default are (x, y, z, w).)
- Twists are ordered [v; ω]: linear part first [m or m/s], angular part second [rad or rad/s], as in
  Pinocchio's ``Motion``. Wrenches (in :mod:`nasrem.wm.forces`) are ordered [f; m] to match.
- Every function that returns an array takes an optional ``out=`` (a float64 array of the result's
  shape, possibly a view such as ``T[:3, :3]``); the result is written into it and returned, so the
  servo cycle can reuse buffers and allocate nothing. Inputs are not validated in these hot functions
  beyond what numpy itself checks; rotation inputs are assumed orthonormal to rounding.

Singular cases are resolved by documented conventions, and every decomposition reproduces the matrix
it came from (see the tests for the tolerances, 1e-12 typically).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from nasrem.errors import KinematicsError

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "FloatArray",
    "Screw",
    "adjoint",
    "angle_axis_to_matrix",
    "euler_zyx_to_matrix",
    "euler_zyz_to_matrix",
    "invert_transform",
    "make_transform",
    "matrix_to_angle_axis",
    "matrix_to_euler_zyx",
    "matrix_to_euler_zyz",
    "matrix_to_quat",
    "matrix_to_rpy",
    "quat_conjugate",
    "quat_multiply",
    "quat_rotate",
    "quat_slerp",
    "quat_to_matrix",
    "rotx",
    "roty",
    "rotz",
    "rpy_to_matrix",
    "screw_to_transform",
    "se3_exp",
    "se3_log",
    "skew",
    "so3_exp",
    "so3_log",
    "transform_from_xyz_rpy",
    "transform_to_screw",
]

GIMBAL_LOCK_EPS = 1e-12
"""Below this value of cos(pitch) (rpy) or sin(β) (Z-Y-Z) the decomposition is treated as gimbal-locked.

Inside that band the two outer angles are not separable from the matrix (their individual values carry
an error of about 1e-16 / GIMBAL_LOCK_EPS rad); the locked branch drops at most this much of the matrix.
"""

PURE_TRANSLATION_EPS = 1e-12
"""Rotation angle [rad] below which :func:`transform_to_screw` reports a pure translation (θ = 0)."""

_HALF_TURN_SIN_EPS = 1e-15  # |sin θ| below this is rounding noise of a half turn
_X_AXIS = (1.0, 0.0, 0.0)  # the axis reported when the rotation (or translation) is zero


def _buffer(out: FloatArray | None, shape: tuple[int, ...]) -> FloatArray:
    return np.empty(shape) if out is None else out


def _sinc(x: float) -> float:
    """sin(x)/x, exact to rounding near 0."""
    if abs(x) < 1e-4:
        return 1.0 - x * x / 6.0
    return math.sin(x) / x


# ----------------------------------------------------------------------------------------------------
# Elementary rotations
# ----------------------------------------------------------------------------------------------------


def rotx(angle: float, out: FloatArray | None = None) -> FloatArray:
    """Rot(x, angle): 3x3 rotation by ``angle`` [rad] about the x axis."""
    c, s = math.cos(angle), math.sin(angle)
    R = _buffer(out, (3, 3))
    R[...] = ((1.0, 0.0, 0.0), (0.0, c, -s), (0.0, s, c))
    return R


def roty(angle: float, out: FloatArray | None = None) -> FloatArray:
    """Rot(y, angle): 3x3 rotation by ``angle`` [rad] about the y axis."""
    c, s = math.cos(angle), math.sin(angle)
    R = _buffer(out, (3, 3))
    R[...] = ((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c))
    return R


def rotz(angle: float, out: FloatArray | None = None) -> FloatArray:
    """Rot(z, angle): 3x3 rotation by ``angle`` [rad] about the z axis."""
    c, s = math.cos(angle), math.sin(angle)
    R = _buffer(out, (3, 3))
    R[...] = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
    return R


def skew(v: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """The 3x3 cross-product matrix [v]×, such that ``skew(v) @ u == np.cross(v, u)``."""
    x, y, z = np.asarray(v, dtype=np.float64).tolist()
    S = _buffer(out, (3, 3))
    S[...] = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    return S


# ----------------------------------------------------------------------------------------------------
# Roll-pitch-yaw and Euler angles
# ----------------------------------------------------------------------------------------------------


def _rpy_rows(
    roll: float, pitch: float, yaw: float
) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def rpy_to_matrix(roll: float, pitch: float, yaw: float, out: FloatArray | None = None) -> FloatArray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) [rad]: roll about the fixed x, then pitch about fixed y, yaw about z.

    This is the note's roll-pitch-yaw series "Rotation(z, α) Rotation(y, β) Rotation(x, γ)" with
    α = yaw, β = pitch, γ = roll, and Pinocchio's ``pin.rpy.rpyToMatrix(roll, pitch, yaw)``.
    """
    R = _buffer(out, (3, 3))
    R[...] = _rpy_rows(roll, pitch, yaw)
    return R


def matrix_to_rpy(R: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Inverse of :func:`rpy_to_matrix`: returns [roll, pitch, yaw] [rad].

    Ranges: roll and yaw in (-π, π], pitch in [-π/2, π/2]. The yaw angle is extracted first and roll
    is computed from Rz(-yaw) R, so the three angles are consistent with each other and reproduce R
    even close to gimbal lock.

    Gimbal lock (pitch = ±π/2, cos(pitch) < :data:`GIMBAL_LOCK_EPS`): only roll - yaw (pitch = +π/2) or
    roll + yaw (pitch = -π/2) is defined; by convention (Craig 1986, §2.8) yaw = 0 and roll carries the
    whole rotation about the locked axis.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, _, _) = np.asarray(R, dtype=np.float64).tolist()
    cp = math.hypot(r00, r10)
    pitch = math.atan2(-r20, cp)
    if cp < GIMBAL_LOCK_EPS:
        yaw = 0.0
        roll = math.atan2(-r12, r11)
    else:
        yaw = math.atan2(r10, r00)
        cy, sy = math.cos(yaw), math.sin(yaw)
        # Rz(-yaw) R = Ry(pitch) Rx(roll): its row 1 is (0, cos roll, -sin roll).
        roll = math.atan2(sy * r02 - cy * r12, cy * r11 - sy * r01)
    rpy = _buffer(out, (3,))
    rpy[...] = (roll, pitch, yaw)
    return rpy


def euler_zyx_to_matrix(alpha: float, beta: float, gamma: float, out: FloatArray | None = None) -> FloatArray:
    """Z-Y-X Euler angles [rad] about the moving axes: Rot(z, α) Rot(y', β) Rot(x'', γ).

    Rotations about moving axes compose in the written order, so this is numerically the roll-pitch-yaw
    matrix with the angles reordered: ``euler_zyx_to_matrix(α, β, γ) == rpy_to_matrix(γ, β, α)``
    (roll = γ, pitch = β, yaw = α).
    """
    return rpy_to_matrix(gamma, beta, alpha, out=out)


def matrix_to_euler_zyx(R: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Inverse of :func:`euler_zyx_to_matrix`: [α, β, γ] [rad] = [yaw, pitch, roll].

    Same ranges and gimbal-lock convention as :func:`matrix_to_rpy`: at β = ±π/2 the first angle α = 0.
    """
    rpy = matrix_to_rpy(R, out=out)
    rpy[0], rpy[2] = rpy[2], rpy[0]
    return rpy


def euler_zyz_to_matrix(alpha: float, beta: float, gamma: float, out: FloatArray | None = None) -> FloatArray:
    """Z-Y-Z Euler angles [rad] about the moving axes: R = Rot(z, α) Rot(y', β) Rot(z'', γ)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    R = _buffer(out, (3, 3))
    R[...] = (
        (ca * cb * cg - sa * sg, -ca * cb * sg - sa * cg, ca * sb),
        (sa * cb * cg + ca * sg, -sa * cb * sg + ca * cg, sa * sb),
        (-sb * cg, sb * sg, cb),
    )
    return R


def matrix_to_euler_zyz(R: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Inverse of :func:`euler_zyz_to_matrix`: [α, β, γ] [rad], α and γ in (-π, π], β in [0, π].

    Gimbal lock (β = 0 or π, sin β < :data:`GIMBAL_LOCK_EPS`): only α + γ (β = 0) or α - γ (β = π) is
    defined; by convention (Craig 1986, §2.8) α = 0 and γ carries the rotation about z.
    """
    (r00, r01, r02), (r10, r11, r12), (_, _, r22) = np.asarray(R, dtype=np.float64).tolist()
    sb = math.hypot(r02, r12)
    beta = math.atan2(sb, r22)
    if sb < GIMBAL_LOCK_EPS:
        alpha = 0.0
        gamma = math.atan2(r10, r11)
    else:
        alpha = math.atan2(r12, r02)
        ca, sa = math.cos(alpha), math.sin(alpha)
        # Rz(-α) R = Ry(β) Rz(γ): its row 1 is (sin γ, cos γ, 0).
        gamma = math.atan2(ca * r10 - sa * r00, ca * r11 - sa * r01)
    zyz = _buffer(out, (3,))
    zyz[...] = (alpha, beta, gamma)
    return zyz


# ----------------------------------------------------------------------------------------------------
# Equivalent angle-axis and the rotation vector (so(3) exponential / logarithm)
# ----------------------------------------------------------------------------------------------------


def _rodrigues(x: float, y: float, z: float, c: float, s: float, C: float, R: FloatArray) -> FloatArray:
    """R = c I + s [k]× + C k kᵀ for a unit axis k = (x, y, z), C = 1 - c computed accurately."""
    R[...] = (
        (c + x * x * C, x * y * C - z * s, x * z * C + y * s),
        (y * x * C + z * s, c + y * y * C, y * z * C - x * s),
        (z * x * C - y * s, z * y * C + x * s, c + z * z * C),
    )
    return R


def angle_axis_to_matrix(axis: npt.ArrayLike, angle: float, out: FloatArray | None = None) -> FloatArray:
    """Rot(k, θ): rotation by ``angle`` θ [rad], right-handed, about the unit axis k (Rodrigues).

    ``axis`` need not be unit (it is normalised); a zero axis raises :class:`KinematicsError`.
    """
    x, y, z = np.asarray(axis, dtype=np.float64).tolist()
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        raise KinematicsError("angle_axis_to_matrix: the rotation axis is the zero vector")
    half = math.sin(0.5 * angle)
    return _rodrigues(x / n, y / n, z / n, math.cos(angle), math.sin(angle), 2.0 * half * half, _buffer(out, (3, 3)))


def _angle_axis(R: npt.ArrayLike) -> tuple[float, float, float, float]:
    """(kx, ky, kz, θ) of a rotation matrix, θ in [0, π]; see :func:`matrix_to_angle_axis`."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=np.float64).tolist()
    # Antisymmetric part: (R - Rᵀ)/2 = sin θ [k]×;  trace: 1 + 2 cos θ.
    vx, vy, vz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = math.atan2(s, c)
    if c >= 0.0:  # θ ≤ π/2: the antisymmetric part gives the axis to full precision
        if s == 0.0:
            return (*_X_AXIS, 0.0)
        return vx / s, vy / s, vz / s, theta
    # θ in (π/2, π]: sin θ vanishes at π, so take the axis from the symmetric part,
    # (R + Rᵀ)/2 - cos θ I = (1 - cos θ) k kᵀ, pivoting on its largest diagonal entry.
    oc = 1.0 - c
    b00, b11, b22 = r00 - c, r11 - c, r22 - c
    b01, b02, b12 = 0.5 * (r01 + r10), 0.5 * (r02 + r20), 0.5 * (r12 + r21)
    if b00 >= b11 and b00 >= b22:
        kx = math.sqrt(b00 / oc)
        ky, kz = b01 / (oc * kx), b02 / (oc * kx)
    elif b11 >= b22:
        ky = math.sqrt(b11 / oc)
        kx, kz = b01 / (oc * ky), b12 / (oc * ky)
    else:
        kz = math.sqrt(b22 / oc)
        kx, ky = b02 / (oc * kz), b12 / (oc * kz)
    n = math.sqrt(kx * kx + ky * ky + kz * kz)
    # k · (sin θ k) = sin θ ≥ 0 fixes the sign below π; within rounding of π keep the pivot positive.
    if kx * vx + ky * vy + kz * vz < -_HALF_TURN_SIN_EPS:
        n = -n
    return kx / n, ky / n, kz / n, theta


def matrix_to_angle_axis(R: npt.ArrayLike, out: FloatArray | None = None) -> tuple[FloatArray, float]:
    """Equivalent angle-axis of a rotation matrix: (unit axis k, angle θ [rad] in [0, π]).

    - θ = 0 (identity): the axis is undefined; [1, 0, 0] is returned.
    - θ ≤ π/2: k comes from the antisymmetric part (R - Rᵀ)/2 = sin θ [k]×.
    - θ > π/2, up to and including π: k comes from the symmetric part (R + Rᵀ)/2 - cos θ I = (1-cos θ) k kᵀ
      (largest-pivot column), its sign from the antisymmetric part. At θ = π, where k and -k are the
      same rotation (sin θ below 1e-15, i.e. rounding noise), the pivot (largest) component is positive.

    ``out`` (3,) receives the axis.
    """
    kx, ky, kz, theta = _angle_axis(R)
    k = _buffer(out, (3,))
    k[...] = (kx, ky, kz)
    return k, theta


def so3_exp(omega: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Rotation matrix of the rotation vector ω = θ k [rad] (the exponential map of so(3)).

    Exact to rounding for every θ including 0 (no division by θ). Same as ``pin.exp3``.
    """
    x, y, z = np.asarray(omega, dtype=np.float64).tolist()
    theta = math.sqrt(x * x + y * y + z * z)
    A = _sinc(theta)  # sin θ / θ
    h = _sinc(0.5 * theta)
    B = 0.5 * h * h  # (1 - cos θ) / θ²
    # R = cos θ I + A [ω]× + B ω ωᵀ, i.e. Rodrigues with the axis scaled by θ.
    return _rodrigues(x, y, z, math.cos(theta), A, B, _buffer(out, (3, 3)))


def so3_log(R: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Rotation vector ω = θ k [rad] of a rotation matrix, |ω| = θ in [0, π] (logarithm of SO(3)).

    Uses :func:`matrix_to_angle_axis`, so it is robust at θ = 0 and at/near θ = π (where the sign of ω
    is a convention: ±π k are the same rotation). Same as ``pin.log3`` away from θ = π.
    """
    kx, ky, kz, theta = _angle_axis(R)
    w = _buffer(out, (3,))
    w[...] = (theta * kx, theta * ky, theta * kz)
    return w


# ----------------------------------------------------------------------------------------------------
# Unit quaternions, stored (w, x, y, z)
# ----------------------------------------------------------------------------------------------------


def quat_to_matrix(q: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Rotation matrix of the quaternion q = (w, x, y, z) (scalar first).

    q need not be exactly unit: the formula uses 2/|q|², so the result is the rotation of q/|q| and is
    orthonormal to rounding. A zero quaternion raises :class:`KinematicsError`.
    """
    w, x, y, z = np.asarray(q, dtype=np.float64).tolist()
    n2 = w * w + x * x + y * y + z * z
    if n2 == 0.0:
        raise KinematicsError("quat_to_matrix: the quaternion is zero")
    s = 2.0 / n2
    R = _buffer(out, (3, 3))
    R[...] = (
        (1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        (s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)),
        (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)),
    )
    return R


def matrix_to_quat(R: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, by Shepperd's largest-pivot method.

    The pivot is the largest of 4w², 4x², 4y², 4z² (read off trace and diagonal), so there is never a
    division by a small number. The result is normalised and put in the hemisphere w ≥ 0 (q and -q are
    the same rotation); when w is exactly 0 (θ = π) the pivot component is positive.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=np.float64).tolist()
    t = r00 + r11 + r22
    if t >= r00 and t >= r11 and t >= r22:
        f = 2.0 * math.sqrt(max(1.0 + t, 0.0))  # 4|w|
        w, x, y, z = 0.25 * f, (r21 - r12) / f, (r02 - r20) / f, (r10 - r01) / f
    elif r00 >= r11 and r00 >= r22:
        f = 2.0 * math.sqrt(max(1.0 + 2.0 * r00 - t, 0.0))  # 4|x|
        w, x, y, z = (r21 - r12) / f, 0.25 * f, (r01 + r10) / f, (r02 + r20) / f
    elif r11 >= r22:
        f = 2.0 * math.sqrt(max(1.0 + 2.0 * r11 - t, 0.0))  # 4|y|
        w, x, y, z = (r02 - r20) / f, (r01 + r10) / f, 0.25 * f, (r12 + r21) / f
    else:
        f = 2.0 * math.sqrt(max(1.0 + 2.0 * r22 - t, 0.0))  # 4|z|
        w, x, y, z = (r10 - r01) / f, (r02 + r20) / f, (r12 + r21) / f, 0.25 * f
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    q = _buffer(out, (4,))
    q[...] = (w / n, x / n, y / n, z / n)
    return q


def quat_multiply(p: npt.ArrayLike, q: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Hamilton product p ⊗ q of (w, x, y, z) quaternions; the rotation of p ⊗ q is R(p) R(q)."""
    pw, px, py, pz = np.asarray(p, dtype=np.float64).tolist()
    qw, qx, qy, qz = np.asarray(q, dtype=np.float64).tolist()
    r = _buffer(out, (4,))
    r[...] = (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )
    return r


def quat_conjugate(q: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Conjugate (w, -x, -y, -z); for a unit quaternion it is the inverse rotation."""
    w, x, y, z = np.asarray(q, dtype=np.float64).tolist()
    r = _buffer(out, (4,))
    r[...] = (w, -x, -y, -z)
    return r


def quat_rotate(q: npt.ArrayLike, v: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """The note's "quaternion as an operator": v' = q ⊗ (0, v) ⊗ q* for a unit quaternion q (w, x, y, z).

    Equal to ``quat_to_matrix(q) @ v``; evaluated as v' = v + w t + u × t with u = (x, y, z) and
    t = 2 u × v (15 multiplications, no matrix). q must be unit (not checked).
    """
    w, x, y, z = np.asarray(q, dtype=np.float64).tolist()
    vx, vy, vz = np.asarray(v, dtype=np.float64).tolist()
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    r = _buffer(out, (3,))
    r[...] = (
        vx + w * tx + y * tz - z * ty,
        vy + w * ty + z * tx - x * tz,
        vz + w * tz + x * ty - y * tx,
    )
    return r


def quat_slerp(q0: npt.ArrayLike, q1: npt.ArrayLike, t: float, out: FloatArray | None = None) -> FloatArray:
    """Spherical linear interpolation between unit quaternions (w, x, y, z), t in [0, 1] (0 → q0, 1 → ±q1).

    Takes the shortest path (q1 is negated when q0 · q1 < 0), so the rotation angle changes uniformly
    with t along the shortest great arc. The arc angle on S³ is computed as 2 atan2(|q0 - q1|, |q0 + q1|)
    and the weights as ratios of sinc, so the result is accurate for nearly equal inputs (no nlerp
    fallback). Values of t outside [0, 1] extrapolate along the same arc.
    """
    a = np.asarray(q0, dtype=np.float64).tolist()
    b = np.asarray(q1, dtype=np.float64).tolist()
    if a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] < 0.0:
        b = [-c for c in b]
    diff = math.sqrt(sum((ai - bi) ** 2 for ai, bi in zip(a, b, strict=True)))
    summ = math.sqrt(sum((ai + bi) ** 2 for ai, bi in zip(a, b, strict=True)))
    omega = 2.0 * math.atan2(diff, summ)  # in [0, π/2] after the hemisphere flip
    s = _sinc(omega)
    wa = (1.0 - t) * _sinc((1.0 - t) * omega) / s  # sin((1-t)Ω) / sin Ω
    wb = t * _sinc(t * omega) / s  # sin(tΩ) / sin Ω
    r = _buffer(out, (4,))
    r[...] = (wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2], wa * a[3] + wb * b[3])
    return r


# ----------------------------------------------------------------------------------------------------
# Homogeneous transforms
# ----------------------------------------------------------------------------------------------------


def make_transform(R: npt.ArrayLike, p: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """T = [[R, p], [0, 0, 0, 1]] from a rotation R (3x3) and a translation p (3,) [m]."""
    T = _buffer(out, (4, 4))
    T[:3, :3] = R
    T[:3, 3] = p
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def transform_from_xyz_rpy(xyz: npt.ArrayLike, rpy: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """T from a translation xyz [m] and roll-pitch-yaw angles [rad] (URDF ``<origin xyz rpy>`` form)."""
    roll, pitch, yaw = np.asarray(rpy, dtype=np.float64).tolist()
    T = _buffer(out, (4, 4))
    T[:3, :3] = _rpy_rows(roll, pitch, yaw)
    T[:3, 3] = xyz
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def invert_transform(T: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """T⁻¹ = [[Rᵀ, -Rᵀ p], [0, 1]]: ``T_b_a`` from ``T_a_b``. ``out`` may be ``T`` itself."""
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz), _ = np.asarray(T, dtype=np.float64).tolist()
    Ti = _buffer(out, (4, 4))
    Ti[...] = (
        (r00, r10, r20, -(r00 * px + r10 * py + r20 * pz)),
        (r01, r11, r21, -(r01 * px + r11 * py + r21 * pz)),
        (r02, r12, r22, -(r02 * px + r12 * py + r22 * pz)),
        (0.0, 0.0, 0.0, 1.0),
    )
    return Ti


def adjoint(T: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """6x6 adjoint of ``T_a_b`` acting on twists ordered [v; ω]: ``twist_a = adjoint(T_a_b) @ twist_b``.

    Ad = [[R, [p]× R], [0, R]] (Pinocchio's ``SE3.action``). A twist [v; ω] here is the velocity v of
    the point at the frame's origin and the angular velocity ω, both in that frame's axes.
    Its inverse is ``adjoint(invert_transform(T))``; wrenches transform with its inverse transpose
    (:func:`nasrem.wm.forces.transform_wrench`).
    """
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz), _ = np.asarray(T, dtype=np.float64).tolist()
    # Columns of [p]× R are p × (columns of R).
    c00, c10, c20 = py * r20 - pz * r10, pz * r00 - px * r20, px * r10 - py * r00
    c01, c11, c21 = py * r21 - pz * r11, pz * r01 - px * r21, px * r11 - py * r01
    c02, c12, c22 = py * r22 - pz * r12, pz * r02 - px * r22, px * r12 - py * r02
    Ad = _buffer(out, (6, 6))
    Ad[...] = (
        (r00, r01, r02, c00, c01, c02),
        (r10, r11, r12, c10, c11, c12),
        (r20, r21, r22, c20, c21, c22),
        (0.0, 0.0, 0.0, r00, r01, r02),
        (0.0, 0.0, 0.0, r10, r11, r12),
        (0.0, 0.0, 0.0, r20, r21, r22),
    )
    return Ad


# ----------------------------------------------------------------------------------------------------
# Screw coordinates (Chasles) and twist coordinates (se(3) exponential / logarithm)
# ----------------------------------------------------------------------------------------------------


class Screw(NamedTuple):
    """A rigid displacement as a screw motion (Chasles' theorem; [ROT84] in the note).

    Rotate by ``angle`` about the line through ``point`` along ``axis`` and translate by
    ``translation`` along that line. The line takes four parameters, the angle one and the translation
    one: the note's six screw coordinates.

    - ``axis``: unit direction ω̂ of the screw axis (3,).
    - ``point``: the point q of the axis closest to the origin (q · ω̂ = 0) [m].
    - ``pitch``: h = d / θ [m/rad]; ``math.inf`` for a pure translation (θ = 0).
    - ``angle``: θ [rad] in [0, π].
    - ``translation``: d = h θ [m] along ω̂ (signed). Use it, not the pitch, to rebuild the motion: it
      stays finite for a pure translation, where h θ would be ∞ · 0.

    Pure translation (θ = 0): ``axis`` is the translation direction, ``point`` the origin (every
    parallel line is a screw axis), ``pitch`` = ∞ and ``translation`` = |p| ≥ 0. The identity is the
    pure translation of length 0 along [1, 0, 0].
    """

    axis: FloatArray
    point: FloatArray
    pitch: float
    angle: float
    translation: float


def transform_to_screw(T: npt.ArrayLike) -> Screw:
    """Screw coordinates of a homogeneous transform (see :class:`Screw`).

    With R = Rot(ω̂, θ) and p the translation, d = ω̂ · p and the axis point q ⊥ ω̂ solves
    (I - R) q = p - d ω̂, i.e. q = ½ (p⊥ + cot(θ/2) ω̂ × p). At θ = π the axis sign is the convention of
    :func:`matrix_to_angle_axis` (both signs give the same T). Below :data:`PURE_TRANSLATION_EPS` the
    rotation is dropped and the motion reported as a pure translation. For small nonzero θ the axis
    point lies far away (|q| ≈ |p⊥| / θ): that is the geometry, not a numerical failure.
    """
    Ta = np.asarray(T, dtype=np.float64)
    kx, ky, kz, theta = _angle_axis(Ta[:3, :3])
    px, py, pz = Ta[:3, 3].tolist()
    if theta < PURE_TRANSLATION_EPS:
        n = math.sqrt(px * px + py * py + pz * pz)
        axis = np.array((px / n, py / n, pz / n) if n > 0.0 else _X_AXIS)
        return Screw(axis, np.zeros(3), math.inf, 0.0, n)
    d = kx * px + ky * py + kz * pz
    cot = math.cos(0.5 * theta) / math.sin(0.5 * theta)
    # ω̂ × p
    cx, cy, cz = ky * pz - kz * py, kz * px - kx * pz, kx * py - ky * px
    q = np.array(
        (
            0.5 * (px - d * kx + cot * cx),
            0.5 * (py - d * ky + cot * cy),
            0.5 * (pz - d * kz + cot * cz),
        )
    )
    return Screw(np.array((kx, ky, kz)), q, d / theta, theta, d)


def screw_to_transform(
    axis: npt.ArrayLike,
    point: npt.ArrayLike,
    angle: float,
    translation: float,
    out: FloatArray | None = None,
) -> FloatArray:
    """T of the screw motion: rotate ``angle`` [rad] about the line (``point``, ``axis``), slide
    ``translation`` [m] along it: R = Rot(ω̂, θ), p = (I - R) q + d ω̂.

    ``axis`` is normalised; ``point`` may be any point of the line. For a :class:`Screw` ``s``:
    ``screw_to_transform(s.axis, s.point, s.angle, s.translation)``.
    """
    x, y, z = np.asarray(axis, dtype=np.float64).tolist()
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        raise KinematicsError("screw_to_transform: the screw axis is the zero vector")
    x, y, z = x / n, y / n, z / n
    T = _buffer(out, (4, 4))
    R = T[:3, :3]
    half = math.sin(0.5 * angle)
    _rodrigues(x, y, z, math.cos(angle), math.sin(angle), 2.0 * half * half, R)
    qx, qy, qz = np.asarray(point, dtype=np.float64).tolist()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    T[:3, 3] = (
        qx - (r00 * qx + r01 * qy + r02 * qz) + translation * x,
        qy - (r10 * qx + r11 * qy + r12 * qz) + translation * y,
        qz - (r20 * qx + r21 * qy + r22 * qz) + translation * z,
    )
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def se3_exp(twist: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """T = exp([v; ω]) for twist coordinates [v; ω] (v [m], ω [rad]); same as ``pin.exp6``.

    R = so3_exp(ω), p = V v with V = I + B [ω]× + C [ω]×², B = (1 - cos θ)/θ², C = (θ - sin θ)/θ³
    (series below θ = 1e-2). The screw of the result has axis ω/θ and pitch (ω · v)/θ².
    """
    vx, vy, vz, x, y, z = np.asarray(twist, dtype=np.float64).tolist()
    theta = math.sqrt(x * x + y * y + z * z)
    T = _buffer(out, (4, 4))
    h = _sinc(0.5 * theta)
    B = 0.5 * h * h
    _rodrigues(x, y, z, math.cos(theta), _sinc(theta), B, T[:3, :3])
    t2 = theta * theta
    C = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 if theta < 1e-2 else (theta - math.sin(theta)) / (t2 * theta)
    # ω × v and ω × (ω × v)
    ax, ay, az = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    bx, by, bz = y * az - z * ay, z * ax - x * az, x * ay - y * ax
    T[:3, 3] = (vx + B * ax + C * bx, vy + B * ay + C * by, vz + B * az + C * bz)
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def se3_log(T: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Twist coordinates [v; ω] with exp([v; ω]) = T, |ω| in [0, π]; same as ``pin.log6`` (θ < π).

    ω = so3_log(R), v = V⁻¹ p with V⁻¹ = I - ½[ω]× + D [ω]×², D = (1 - (θ/2) cot(θ/2))/θ² (series below
    θ = 1e-2). At θ = π the sign of ω is the convention of :func:`matrix_to_angle_axis`.
    """
    Ta = np.asarray(T, dtype=np.float64)
    kx, ky, kz, theta = _angle_axis(Ta[:3, :3])
    px, py, pz = Ta[:3, 3].tolist()
    x, y, z = theta * kx, theta * ky, theta * kz
    t2 = theta * theta
    if theta < 1e-2:
        D = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    else:
        half = 0.5 * theta
        D = (1.0 - half * math.cos(half) / math.sin(half)) / t2
    ax, ay, az = y * pz - z * py, z * px - x * pz, x * py - y * px
    bx, by, bz = y * az - z * ay, z * ax - x * az, x * ay - y * ax
    xi = _buffer(out, (6,))
    xi[...] = (px - 0.5 * ax + D * bx, py - 0.5 * ay + D * by, pz - 0.5 * az + D * bz, x, y, z)
    return xi
