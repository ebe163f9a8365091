"""Link transforms from kinematic parameters: Denavit-Hartenberg and Whitney-Lozinski (NIST TN 1258 §5.1).

Two Denavit-Hartenberg forms are in use, and the robot descriptions say which one each robot uses
(see /work/shared/reference/robot-parameters.md):

- standard (Denavit-Hartenberg 1955, Paul 1981): A_i = Rot(z, θ_i) Trans(z, d_i) Trans(x, a_i) Rot(x, α_i),
  link frame i at the distal end of link i (:func:`dh_standard`);
- modified (Craig 1986): A_i = Rot(x, α_{i-1}) Trans(x, a_{i-1}) Rot(z, θ_i) Trans(z, d_i); this is the
  A_i matrix printed in §5.1 of the note (:func:`dh_modified`).

A row of parameters is ``(a, alpha, d, theta)`` in both conventions (for the modified one read
``(a_{i-1}, alpha_{i-1}, d_i, theta_i)``), exactly the columns "a, alpha, d, theta offset" of the
parameter tables. The joint variable q_i is added to θ_i for a revolute joint and to d_i for a
prismatic joint; the other one is constant. :class:`DHChain` validates a table once and evaluates
T_N = A_1 ... A_N without allocating.

The Whitney-Lozinski model ([STO87]; the S-model derives from it) uses six parameters per link,
W_i = Rot(y, θ_i) Trans(0, y_i, z_i) Rot(z, φ_i) Rot(y, Ω_i) Rot(x, Ψ_i) (:func:`w_matrix`). The joint
axis of a W link is the y axis of the previous frame, and frames can be put where the link physically
is, so the parameters stay bounded when consecutive axes are nearly parallel, where a DH d parameter
grows like 1/misalignment (the note's §4.1.1; the tests demonstrate both). Any rigid transform has W
parameters (:func:`w_params_from_transform`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from nasrem.errors import ConfigError
from nasrem.wm.representations import FloatArray, matrix_to_rpy

__all__ = [
    "DHChain",
    "chain_transform",
    "dh_modified",
    "dh_standard",
    "w_matrix",
    "w_params_from_transform",
]

CONVENTIONS = ("standard", "modified")
_JOINT_TYPES = {"revolute": False, "r": False, "prismatic": True, "p": True}
_EYE4 = np.eye(4)
_EYE4.flags.writeable = False


def dh_standard(a: float, alpha: float, d: float, theta: float, out: FloatArray | None = None) -> FloatArray:
    """Standard DH link transform A = Rot(z, θ) Trans(z, d) Trans(x, a) Rot(x, α) (Paul 1981).

    ``a``, ``d`` [m], ``alpha``, ``theta`` [rad]. Maps coordinates in link frame i to frame i-1.
    """
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    A = np.empty((4, 4)) if out is None else out
    A[...] = (
        (ct, -st * ca, st * sa, a * ct),
        (st, ct * ca, -ct * sa, a * st),
        (0.0, sa, ca, d),
        (0.0, 0.0, 0.0, 1.0),
    )
    return A


def dh_modified(a_prev: float, alpha_prev: float, d: float, theta: float, out: FloatArray | None = None) -> FloatArray:
    """Modified DH link transform A_i = Rot(x, α_{i-1}) Trans(x, a_{i-1}) Rot(z, θ_i) Trans(z, d_i) (Craig).

    The matrix printed in §5.1 of the note. ``a_prev``, ``d`` [m], ``alpha_prev``, ``theta`` [rad].
    """
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha_prev), math.sin(alpha_prev)
    A = np.empty((4, 4)) if out is None else out
    A[...] = (
        (ct, -st, 0.0, a_prev),
        (st * ca, ct * ca, -sa, -sa * d),
        (st * sa, ct * sa, ca, ca * d),
        (0.0, 0.0, 0.0, 1.0),
    )
    return A


class DHChain:
    """A serial chain described by a DH table, validated once, evaluated without allocation.

    Args:
        dh_rows: (N, 4) rows ``(a [m], alpha [rad], d [m], theta [rad])``; for a revolute joint θ is
            the offset added to q (θ_i = q_i + theta), for a prismatic joint d is (d_i = q_i + d).
        convention: ``"standard"`` or ``"modified"`` (see the module docstring).
        joint_types: N entries ``"revolute"`` / ``"prismatic"`` (or ``"R"`` / ``"P"``, any case);
            ``None`` means all revolute.

    Raises:
        ConfigError: naming the argument at fault (shape, non-finite value, unknown convention or
            joint type).

    The evaluation methods share internal buffers: one chain object per thread.
    """

    def __init__(
        self,
        dh_rows: npt.ArrayLike,
        convention: str = "standard",
        joint_types: Sequence[str] | None = None,
    ) -> None:
        rows = np.array(dh_rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 4 or rows.shape[0] == 0:
            raise ConfigError(
                "dh_rows", f"expected an (N, 4) table of (a, alpha, d, theta) with N >= 1, got {rows.shape}"
            )
        if not np.all(np.isfinite(rows)):
            raise ConfigError("dh_rows", "contains a non-finite value")
        if convention not in CONVENTIONS:
            raise ConfigError("convention", f"{convention!r} is not one of {', '.join(CONVENTIONS)}")
        n = rows.shape[0]
        types = ["revolute"] * n if joint_types is None else list(joint_types)
        if len(types) != n:
            raise ConfigError("joint_types", f"{len(types)} entries for {n} DH rows")
        prismatic = []
        for i, t in enumerate(types):
            key = str(t).lower()
            if key not in _JOINT_TYPES:
                raise ConfigError(f"joint_types[{i}]", f"{t!r} is not 'revolute' or 'prismatic' ('R' / 'P')")
            prismatic.append(_JOINT_TYPES[key])
        rows.flags.writeable = False
        self._rows = rows
        self._row_list: list[tuple[float, float, float, float]] = [(r[0], r[1], r[2], r[3]) for r in rows.tolist()]
        self._prismatic = tuple(prismatic)
        self._convention = convention
        self._link = dh_standard if convention == "standard" else dh_modified
        self._A = np.empty((4, 4))
        self._T = np.empty((4, 4))
        self._tmp = np.empty((4, 4))

    @property
    def n_joints(self) -> int:
        """Number of joints N (rows of the table)."""
        return len(self._row_list)

    @property
    def convention(self) -> str:
        """``"standard"`` or ``"modified"``."""
        return self._convention

    @property
    def dh_rows(self) -> FloatArray:
        """The (N, 4) table (a, alpha, d, theta), read-only."""
        return self._rows

    @property
    def prismatic(self) -> tuple[bool, ...]:
        """Per joint, True if prismatic."""
        return self._prismatic

    def link_transform(self, i: int, q_i: float, out: FloatArray | None = None) -> FloatArray:
        """A_{i+1}(q_i): the transform of link frame i+1 in frame i for joint index i (0-based)."""
        a, alpha, d, theta = self._row_list[i]
        if self._prismatic[i]:
            return self._link(a, alpha, d + q_i, theta, out)
        return self._link(a, alpha, d, theta + q_i, out)

    def transform(self, q: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """T_N = A_1(q_1) ... A_N(q_N): the last link frame in the base frame 0 (q [rad] or [m])."""
        qs = np.asarray(q, dtype=np.float64).tolist()
        if len(qs) != len(self._row_list):
            raise ValueError(f"q has {len(qs)} entries, the chain has {len(self._row_list)} joints")
        T, tmp, A = self._T, self._tmp, self._A
        self.link_transform(0, qs[0], T)
        for i in range(1, len(qs)):
            self.link_transform(i, qs[i], A)
            np.matmul(T, A, out=tmp)
            T, tmp = tmp, T
        self._T, self._tmp = T, tmp
        if out is None:
            return T.copy()
        out[...] = T
        return out

    def frame_transforms(self, q: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """(N + 1, 4, 4) stack T_0 = I, T_1 = A_1, ..., T_N = A_1 ... A_N: every link frame in frame 0."""
        qs = np.asarray(q, dtype=np.float64).tolist()
        if len(qs) != len(self._row_list):
            raise ValueError(f"q has {len(qs)} entries, the chain has {len(self._row_list)} joints")
        Ts = np.empty((len(qs) + 1, 4, 4)) if out is None else out
        Ts[0] = _EYE4
        for i, qi in enumerate(qs):
            self.link_transform(i, qi, self._A)
            np.matmul(Ts[i], self._A, out=Ts[i + 1])
        return Ts


def chain_transform(
    dh_rows: npt.ArrayLike,
    q: npt.ArrayLike,
    convention: str = "standard",
    joint_types: Sequence[str] | None = None,
) -> FloatArray:
    """One-shot T_N = A_1 ... A_N of a DH table (see :class:`DHChain` for the arguments).

    Validates the table at every call: build a :class:`DHChain` once for use inside a cycle.
    """
    return DHChain(dh_rows, convention, joint_types).transform(q)


def w_matrix(
    theta: float,
    y: float,
    z: float,
    phi: float,
    omega: float,
    psi: float,
    out: FloatArray | None = None,
) -> FloatArray:
    """Whitney-Lozinski link transform W = Rot(y, θ) Trans(0, y, z) Rot(z, φ) Rot(y, Ω) Rot(x, Ψ).

    ``y``, ``z`` [m]; ``theta``, ``phi``, ``omega``, ``psi`` [rad]. θ is the joint variable (plus its
    offset) of a revolute joint about the y axis of the previous frame. The rotation is
    Ry(θ) · Rz(φ) Ry(Ω) Rx(Ψ) and the origin is Ry(θ) (0, y, z) = (z sin θ, y, z cos θ).
    """
    ct, st = math.cos(theta), math.sin(theta)
    cf, sf = math.cos(phi), math.sin(phi)
    co, so = math.cos(omega), math.sin(omega)
    cp, sp = math.cos(psi), math.sin(psi)
    # M = Rz(φ) Ry(Ω) Rx(Ψ), rows m0, m1, m2
    m00, m01, m02 = cf * co, cf * so * sp - sf * cp, cf * so * cp + sf * sp
    m10, m11, m12 = sf * co, sf * so * sp + cf * cp, sf * so * cp - cf * sp
    m20, m21, m22 = -so, co * sp, co * cp
    W = np.empty((4, 4)) if out is None else out
    W[...] = (
        (ct * m00 + st * m20, ct * m01 + st * m21, ct * m02 + st * m22, z * st),
        (m10, m11, m12, y),
        (ct * m20 - st * m00, ct * m21 - st * m01, ct * m22 - st * m02, z * ct),
        (0.0, 0.0, 0.0, 1.0),
    )
    return W


def w_params_from_transform(T: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """Whitney-Lozinski parameters [θ, y, z, φ, Ω, Ψ] of a rigid transform: ``w_matrix(*p) == T``.

    Exact inverse of :func:`w_matrix`: θ = atan2(p_x, p_z) and z = hypot(p_x, p_z) ≥ 0 place the origin,
    y = p_y, and (Ψ, Ω, φ) are the roll-pitch-yaw angles of Rot(y, -θ) R (:func:`matrix_to_rpy`, with its
    gimbal-lock convention φ = 0 at Ω = ±π/2). θ = 0 when the origin is on the y axis.
    Use it to express a link whose joint axis is y of the previous frame: with the joint variable q,
    ``w_matrix(q + θ, y, z, φ, Ω, Ψ) = Rot(y, q) T``.
    """
    Ta = np.asarray(T, dtype=np.float64)
    px, py, pz = Ta[:3, 3].tolist()
    theta = math.atan2(px, pz)
    ct, st = math.cos(theta), math.sin(theta)
    r0, r1, r2 = Ta[:3, :3].tolist()
    # M = Ry(-θ) R: rows (c r0 - s r2, r1, s r0 + c r2)
    M = (
        [ct * a - st * b for a, b in zip(r0, r2, strict=True)],
        r1,
        [st * a + ct * b for a, b in zip(r0, r2, strict=True)],
    )
    psi, omega, phi = matrix_to_rpy(M).tolist()
    params = np.empty(6) if out is None else out
    params[...] = (theta, py, math.hypot(px, pz), phi, omega, psi)
    return params
