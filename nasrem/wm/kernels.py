"""World Modeling's per-cycle arithmetic on small matrices as compiled kernels (numba).

- :func:`singularity_robust_inverse` (behind :class:`nasrem.wm.inverses.InverseSupport`): the
  singularity-robust inverse of a k x N Jacobian (k, N ≤ 7 on the shipped arms) is a few hundred flops:
  J Jᵀ, its Cholesky factor, the damped factor near a singularity, two triangular solves and
  N = I - J⁺ J. Made as numpy and LAPACK calls from Python it is nine calls, each costing more than its
  arithmetic (0.3-1.5 µs against tens of ns); here it is one call. The factorisation is the textbook
  Cholesky–Crout recurrence (LAPACK's unblocked ``potf2`` does the same operations; its sums may run in
  another order), so the results agree with LAPACK's to the rounding of the Cholesky route, not bit
  for bit (``tests/test_wm_kernels.py``).
- :func:`coulomb_viscous_friction` (behind :meth:`nasrem.wm.dynamics.FrictionModel.compute` without
  smoothing): five ufunc calls as one, in their order, equal to the bit.

The signatures are declared, with layout-agnostic arrays: the kernels are compiled, or loaded from
``cache=True``'s files beside this module, when the module is first imported, and never in a cycle.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(
    "boolean(float64[:,:], float64, float64[:,:])",
    cache=True,
    nogil=True,
)
def cholesky_lower(A: np.ndarray, lam: float, L: np.ndarray) -> bool:
    """L Lᵀ = A + λ I into the lower triangle of ``L`` (k x k; A symmetric, only its lower half read).

    False when A + λI is not (numerically) positive definite: a pivot not > 0, or not finite.
    """
    k = A.shape[0]
    for j in range(k):
        d = A[j, j] + lam
        for p in range(j):
            d -= L[j, p] * L[j, p]
        if not d > 0.0 or not math.isfinite(d):
            return False
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, k):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / d
    return True


@njit(
    "UniTuple(float64, 3)(float64[:,:], float64, float64, float64[:,:], float64[:,:], float64[:,:], float64[:,:])",
    cache=True,
    nogil=True,
)
def singularity_robust_inverse(
    J: np.ndarray,
    w0: float,
    lambda_max: float,
    JJt: np.ndarray,
    L: np.ndarray,
    J_inv: np.ndarray,
    N: np.ndarray,
) -> tuple[float, float, float]:
    """Nakamura & Hanafusa's inverse of the k x N Jacobian ``J``, into preallocated arrays.

    Computes JJt = J Jᵀ (k x k), its factor L (k x k, lower), w = √det(J Jᵀ) = ∏ L_ii (0 where J Jᵀ is
    not positive definite), λ = λ_max (1 - w/w0)² where w < w0 (else 0, and the factor is reused),
    J_inv = Jᵀ (J Jᵀ + λ I)⁻¹ (N x k) and N = I - J_inv J (N x N).

    Returns (w, λ, ok): ok is 0.0 when J Jᵀ + λ I is not positive definite (λ_max = 0 and J lost rank;
    J_inv and N are then left as they were), else 1.0.
    """
    k, n = J.shape
    for i in range(k):
        for j in range(i + 1):
            s = 0.0
            for c in range(n):
                s += J[i, c] * J[j, c]
            JJt[i, j] = s
            JJt[j, i] = s
    ok = cholesky_lower(JJt, 0.0, L)
    w = 0.0
    if ok:
        w = 1.0
        for i in range(k):
            w *= L[i, i]
    lam = 0.0
    if w < w0:
        lam = lambda_max * (1.0 - w / w0) ** 2
    if lam > 0.0:
        ok = cholesky_lower(JJt, lam, L)
    if not ok:
        return w, lam, 0.0
    # (J Jᵀ + λ I) X = J column by column (L y = J[:, c], Lᵀ x = y): J_inv[c, :] = x.
    for c in range(n):
        for i in range(k):
            s = J[i, c]
            for p in range(i):
                s -= L[i, p] * J_inv[c, p]
            J_inv[c, i] = s / L[i, i]
        for i in range(k - 1, -1, -1):
            s = J_inv[c, i]
            for p in range(i + 1, k):
                s -= L[p, i] * J_inv[c, p]
            J_inv[c, i] = s / L[i, i]
    for r in range(n):
        for c in range(n):
            s = 0.0
            for i in range(k):
                s += J_inv[r, i] * J[i, c]
            N[r, c] = (1.0 if r == c else 0.0) - s
    return w, lam, 1.0


@njit("void(float64[:], float64[:], float64[:], float64[:], float64[:])", cache=True, nogil=True)
def coulomb_viscous_friction(
    qd: np.ndarray, neg_sym: np.ndarray, neg_asym: np.ndarray, neg_viscous: np.ndarray, out: np.ndarray
) -> None:
    """τ_f = (-sym) sign θ̇ + (-asym) |sign θ̇| + (-B G²) θ̇ [N m] into ``out`` (N,), summed in that order
    (:meth:`nasrem.wm.dynamics.FrictionModel.compute` without smoothing); sign as numpy's (0 at ±0, NaN
    at NaN)."""
    for j in range(qd.shape[0]):
        v = qd[j]
        s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else (0.0 if v == 0.0 else v))
        out[j] = (neg_sym[j] * s + neg_asym[j] * abs(s)) + neg_viscous[j] * v
