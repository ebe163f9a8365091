"""Inverses of the manipulator Jacobian (NIST TN 1258 §4.1.2, §5.2).

- :func:`exact_inverse`: J⁻¹ for a square, non-singular J (θ̇ = J⁻¹ ẋ).
- :func:`block_triangular_inverse`: J⁻¹ for a spherical wrist, J = [J11 0; J21 J22] at the wrist centre,
  J⁻¹ = [J11⁻¹ 0; -J22⁻¹ J21 J11⁻¹ J22⁻¹] (two 3x3 inverses instead of one 6x6; Paul & Zhang 1986).
- :func:`pseudoinverse`: J⁺ = Jᵀ (J Jᵀ)⁻¹ through a Cholesky factorisation of the symmetric positive
  definite J Jᵀ (minimum-norm joint rates; full row rank required).
- :func:`damped_inverse`: Nakamura & Hanafusa's singularity-robust inverse Jᵀ (J Jᵀ + λ I)⁻¹, with
  :func:`singularity_robust_lambda` raising λ as the manipulability w = √det(J Jᵀ) falls below w0.
- :func:`nullspace_projector`: N = I - J⁺ J; θ̇ = J⁺ ẋ + N φ leaves the tool motion unchanged.

:class:`InverseSupport` does the same into preallocated arrays for the servo-rate kinematics process.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla  # LAPACK's potrf, potrs

from nasrem.errors import SingularConfiguration

# Imported with this module, not when a support is built: a support may be built in a cycle (a change
# of C_o or of the task rows), and the kernel's first load in a process takes 0.1-0.3 s. The node
# processes' fork server imports it once for all of them.
from nasrem.wm.kernels import singularity_robust_inverse

#: Below this reciprocal condition number an exact inverse is refused.
RCOND_MIN = 1e-10

# LAPACK's Cholesky factorisation and solve (double precision), called directly: the array-API wrappers
# (``scipy.linalg.cho_factor`` / ``cho_solve``) check and copy their arguments for several µs per call,
# more than factorising a 6x6 costs.
_POTRF, _POTRS = sla.get_lapack_funcs(("potrf", "potrs"), (np.zeros((1, 1)),))


def _cholesky_solve_t(A: np.ndarray, B: np.ndarray, singular: str) -> np.ndarray:
    """(A⁻¹ B)ᵀ for a symmetric positive definite A (which it overwrites); :class:`SingularConfiguration`
    with the message ``singular`` when A is not (numerically) positive definite."""
    c, info = _POTRF(A, lower=1, clean=0, overwrite_a=1)
    if info != 0:
        raise SingularConfiguration(singular)
    return _POTRS(c, B, lower=1)[0].T


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa's manipulability w = √det(J Jᵀ) (zero at a singularity)."""
    return math.sqrt(max(np.linalg.det(J @ J.T), 0.0))


def exact_inverse(J: np.ndarray) -> np.ndarray:
    """J⁻¹ of a square Jacobian; :class:`SingularConfiguration` when J has (numerically) lost rank."""
    if J.shape[0] != J.shape[1]:
        raise ValueError(f"exact inverse needs a square Jacobian, got {J.shape}; use the pseudoinverse")
    s = np.linalg.svd(J, compute_uv=False)
    if s[-1] <= RCOND_MIN * s[0]:
        raise SingularConfiguration(f"Jacobian is singular (σ_min/σ_max = {s[-1] / s[0]:.2e})")
    return np.linalg.inv(J)


def block_triangular_inverse(J: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """J⁻¹ for J = [J11 0; J21 J22] (6x6, spherical wrist, rows [v; ω] at the wrist centre).

    Raises ValueError when the upper-right block is not zero (to ``tol``), and
    :class:`SingularConfiguration` when J11 (arm) or J22 (wrist) is singular.
    """
    if J.shape != (6, 6):
        raise ValueError(f"block-triangular inverse needs a 6x6 Jacobian, got {J.shape}")
    if np.abs(J[:3, 3:]).max() > tol * max(1.0, np.abs(J).max()):
        raise ValueError("the upper-right 3x3 block of J is not zero: not a spherical wrist at the wrist centre")
    J11, J21, J22 = J[:3, :3], J[3:, :3], J[3:, 3:]
    try:
        J11_inv = exact_inverse(J11)
    except SingularConfiguration as exc:
        raise SingularConfiguration(f"arm block J11: {exc}") from None
    try:
        J22_inv = exact_inverse(J22)
    except SingularConfiguration as exc:
        raise SingularConfiguration(f"wrist block J22: {exc}") from None
    out = np.zeros((6, 6))
    out[:3, :3] = J11_inv
    out[3:, 3:] = J22_inv
    out[3:, :3] = -J22_inv @ J21 @ J11_inv
    return out


def pseudoinverse(J: np.ndarray) -> np.ndarray:
    """Right pseudoinverse J⁺ = Jᵀ (J Jᵀ)⁻¹ via Cholesky of J Jᵀ (J of full row rank)."""
    return _cholesky_solve_t(J @ J.T, J, "J Jᵀ is not positive definite: J has lost row rank")


def singularity_robust_lambda(w: float, w0: float, lambda_max: float) -> float:
    """Nakamura & Hanafusa's damping: λ = λ_max (1 - w/w0)² for w < w0, else 0."""
    if w >= w0:
        return 0.0
    return lambda_max * (1.0 - w / w0) ** 2


def damped_inverse(J: np.ndarray, lam: float) -> np.ndarray:
    """Singularity-robust inverse Jᵀ (J Jᵀ + λ I)⁻¹ (λ ≥ 0 [same units as J Jᵀ]); exact J⁺ at λ = 0.

    :class:`SingularConfiguration` when J Jᵀ + λ I is not positive definite (λ = 0 and J lost rank)."""
    JJt = J @ J.T
    JJt.flat[:: JJt.shape[0] + 1] += lam  # the diagonal
    return _cholesky_solve_t(JJt, J, "J Jᵀ + λI is not positive definite: λ = 0 and J has lost row rank")


def nullspace_projector(J: np.ndarray, J_pinv: np.ndarray | None = None) -> np.ndarray:
    """N = I - J⁺ J: joint motions N φ do not move the task (J N = 0)."""
    Jp = pseudoinverse(J) if J_pinv is None else J_pinv
    return np.eye(J.shape[1]) - Jp @ J


class InverseSupport:
    """Preallocated singularity-robust inverse and null-space projector for a k x N Jacobian.

    ``update(J)`` computes, without allocating: w (manipulability), λ (Nakamura), J_inv (the damped
    inverse, exactly J⁺ or J⁻¹ away from singularities, where λ = 0) and N = I - J_inv J.

    The arithmetic is one compiled call (:func:`nasrem.wm.kernels.singularity_robust_inverse`): made
    as numpy and LAPACK calls it is nine calls that cost more than their flops. The manipulability
    comes from the Cholesky factor, J Jᵀ = L Lᵀ: w = √det(J Jᵀ) = ∏ L_ii; a J Jᵀ that is not
    numerically positive definite (J has lost rank) has w = 0. Only when w < w0 is J Jᵀ + λ I
    factorised again.
    """

    def __init__(
        self,
        rows: int,
        dof: int,
        w0: float = 0.01,
        lambda_max: float = 0.02,
        out_J_inv: np.ndarray | None = None,
        out_N: np.ndarray | None = None,
    ) -> None:
        """``out_J_inv`` (N x k) and ``out_N`` (N x N): arrays J_inv and N are computed into (e.g. a
        record's fields, so that nothing is copied after); default: its own."""
        self.rows, self.dof = rows, dof
        self.w0, self.lambda_max = w0, lambda_max
        self.JJt = np.zeros((rows, rows))
        self._L = np.zeros((rows, rows))  # the Cholesky factor of J Jᵀ (+ λ I), lower triangle
        if out_J_inv is not None and out_J_inv.shape != (dof, rows):
            raise ValueError(f"out_J_inv: expected a ({dof}, {rows}) array, got {out_J_inv.shape}")
        if out_N is not None and out_N.shape != (dof, dof):
            raise ValueError(f"out_N: expected a ({dof}, {dof}) array, got {out_N.shape}")
        self.J_inv = np.zeros((dof, rows)) if out_J_inv is None else out_J_inv
        self.N = np.zeros((dof, dof)) if out_N is None else out_N
        self._kernel = singularity_robust_inverse
        self.w = 0.0
        self.lam = 0.0

    def update(self, J: np.ndarray) -> None:
        """w, λ, J_inv and N for the k x N Jacobian J (SingularConfiguration if λ_max = 0 and J lost rank)."""
        w, lam, ok = self._kernel(J, self.w0, self.lambda_max, self.JJt, self._L, self.J_inv, self.N)
        self.w, self.lam = w, lam
        if not ok:
            raise SingularConfiguration(f"J Jᵀ + λI is not positive definite (λ = {lam:.3g}, w = {w:.3g})")


def _inverse3(A: np.ndarray, out: np.ndarray) -> float:
    """The inverse of a 3x3 matrix by its adjugate into ``out``; returns det A (``out`` unchanged at 0)."""
    a, b, c, d, e, f, g, h, i = A.ravel().tolist()
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    if det == 0.0:
        return 0.0
    k = 1.0 / det
    out[...] = (
        (co0 * k, (c * h - b * i) * k, (b * f - c * e) * k),
        (co1 * k, (a * i - c * g) * k, (c * d - a * f) * k),
        (co2 * k, (b * g - a * h) * k, (a * e - b * d) * k),
    )
    return det


class BlockTriangularInverse:
    """J⁻¹ of a 6-joint arm with a spherical wrist through its wrist-centre Jacobian (§4.1.2; Paul & Zhang).

    The tool Jacobian J (rows [v; ω] in some axes) and the wrist centre's differ by the tool's lever r
    (from the wrist centre to the tool point, in the same axes): v_tool = v_wc + ω × r, so
    J = [I -[r]×; 0 I] J_wc with J_wc = [J11 0; J21 J22] (the wrist's joints do not move its centre), and

        J⁻¹ = J_wc⁻¹ [I [r]×; 0 I],   J_wc⁻¹ = [J11⁻¹ 0; -J22⁻¹ J21 J11⁻¹ J22⁻¹],

    two 3x3 inverses (by their adjugates) instead of a 6x6 factorisation; w = |det J| = |det J11 det J22|
    is the manipulability. :meth:`update` returns False where w < ``w0``: near a singularity the caller
    takes the singularity-robust inverse instead (:class:`InverseSupport`), so this one is exact where it
    is used. N = I - J⁻¹ J = 0 (no redundancy). Preallocated: J_inv, N, w.
    """

    def __init__(self, w0: float = 0.01) -> None:
        self.w0 = w0
        self.J_inv = np.zeros((6, 6))
        self.N = np.zeros((6, 6))
        self.w = 0.0
        self.lam = 0.0
        self._S = np.zeros((3, 3))  # [r]×
        self._J_wc_v = np.zeros((3, 6))
        self._inv11 = np.zeros((3, 3))
        self._inv22 = np.zeros((3, 3))
        self._X = np.zeros((3, 3))
        self._tmp = np.zeros((3, 3))

    def update(self, J: np.ndarray, r: np.ndarray) -> bool:
        """J⁻¹ for the 6x6 tool Jacobian J and lever r (3,) [m]; False (J_inv left as it was) when w < w0."""
        S = self._S
        x, y, z = r.tolist()
        S[0, 1], S[0, 2], S[1, 0], S[1, 2], S[2, 0], S[2, 1] = -z, y, z, -x, -y, x
        Jv, Jw = J[:3], J[3:]
        Jwc = self._J_wc_v
        np.matmul(S, Jw, out=Jwc)
        np.add(Jv, Jwc, out=Jwc)  # v_wc = v_tool - ω × r = v_tool + [r]× ω
        det11 = _inverse3(Jwc[:, :3], self._inv11)
        det22 = _inverse3(Jw[:, 3:], self._inv22)
        self.w = w = abs(det11 * det22)
        if w < self.w0 or det11 == 0.0 or det22 == 0.0:
            return False
        X, out = self._X, self.J_inv
        np.matmul(self._inv22, Jw[:, :3], out=self._tmp)
        np.matmul(self._tmp, self._inv11, out=X)
        np.negative(X, out=X)  # -J22⁻¹ J21 J11⁻¹
        out[:3, :3] = self._inv11
        np.matmul(self._inv11, S, out=out[:3, 3:])
        out[3:, :3] = X
        np.matmul(X, S, out=out[3:, 3:])
        out[3:, 3:] += self._inv22
        return True
