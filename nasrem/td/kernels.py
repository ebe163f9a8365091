"""The executor's per-cycle arithmetic on joint vectors as compiled kernels (numba).

The joint-space computed torque and the demand's tail (τ_avd, the bumpless blend, the saturation count,
the clip to the limits) are about twenty whole-array numpy calls on N-vectors, each a Python call that
costs more than its arithmetic (0.4-1 µs against a few ns). Here they are two calls over the same
arrays, in the same order of operations but for the two matrix-vector products A v and C θ̇, whose sums
go left to right where BLAS uses its own order (so the torques may differ from the numpy formulation in
the last bits; ``tests/test_td_kernels.py`` checks both against it).

The signatures are declared, with layout-agnostic arrays: the kernels are compiled, or loaded from
``cache=True``'s files beside this module, when it is first imported (by the fork server, which
preloads the node modules), never in a cycle.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(
    "void(float64[:], float64[:], float64[:], float64[:], float64[:], float64[:,:], float64[:,:], float64[:],"
    " float64[:], float64[:], float64[:], float64[:], float64[:], float64[:], float64[:], float64[:])",
    cache=True,
    nogil=True,
)
def computed_torque_demand(
    q_d: np.ndarray,
    q: np.ndarray,
    qd_d: np.ndarray,
    qd: np.ndarray,
    qdd_d: np.ndarray,
    A: np.ndarray,
    C: np.ndarray,
    g: np.ndarray,
    friction: np.ndarray,
    kp: np.ndarray,
    kv: np.ndarray,
    e: np.ndarray,
    ed: np.ndarray,
    b: np.ndarray,
    v: np.ndarray,
    out: np.ndarray,
) -> None:
    """τ = A [Kp e + Kv ė + θ̈_d] + C θ̇ + g - friction [N m] into ``out`` (:func:`nasrem.wm.control.computed_torque`).

    Args (N joints): θ_d, θ [rad], θ̇_d, θ̇ [rad/s], θ̈_d [rad/s²] (N,); A (N, N) [kg m²], C (N, N)
    [kg m²/s], g and the friction torque (N,) [N m]; the diagonal gains Kp [1/s²], Kv [1/s] (N,).
    Writes e = θ_d - θ, ė = θ̇_d - θ̇, b = C θ̇ and the servo acceleration v (N,) on the way.
    """
    n = q.shape[0]
    for j in range(n):
        e[j] = q_d[j] - q[j]
        ed[j] = qd_d[j] - qd[j]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += C[i, j] * qd[j]
        b[i] = s
    for j in range(n):
        v[j] = (kp[j] * e[j] + kv[j] * ed[j]) + qdd_d[j]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += A[i, j] * v[j]
        out[i] = ((s + b[i]) + g[i]) - friction[i]


@njit(
    "boolean(float64[:], float64[:], float64[:], float64[:], boolean, float64, float64[:], float64[:], float64[:])",
    cache=True,
    nogil=True,
)
def limit_demand(
    demand: np.ndarray,
    tau_avd: np.ndarray,
    last_demand: np.ndarray,
    blend_offset: np.ndarray,
    start_blend: bool,
    blend_factor: float,
    limits: np.ndarray,
    neg_limits: np.ndarray,
    tau: np.ndarray,
) -> bool:
    """The demand's tail of :meth:`nasrem.td.executor.ServoExecutor.compute`, in place.

    demand += τ_avd; at a switch (``start_blend``) the step from the last demand is kept in
    ``blend_offset``; demand += blend_offset · ``blend_factor`` (0 when no blend runs); ``last_demand``
    = demand; τ = demand clipped to [``neg_limits``, ``limits``] [N m] (a NaN demand stays NaN, as
    numpy's minimum and maximum keep it). Returns whether any |demand| exceeds its limit.
    """
    n = demand.shape[0]
    for j in range(n):
        demand[j] += tau_avd[j]
    if start_blend:
        for j in range(n):
            blend_offset[j] = last_demand[j] - demand[j]
    if blend_factor != 0.0:
        for j in range(n):
            demand[j] += blend_offset[j] * blend_factor
    over = False
    for j in range(n):
        d = demand[j]
        last_demand[j] = d
        lim = limits[j]
        if abs(d) > lim:
            over = True
        t = lim if d > lim else d
        tau[j] = neg_limits[j] if t < neg_limits[j] else t
    return over


@njit(
    "void(float64[:,:], float64, float64[:], float64[:], float64[:], float64[:])",
    cache=True,
    nogil=True,
)
def quintic_segment(
    c: np.ndarray, tau: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray
) -> None:
    """A quintic segment z(τ) = Σ c_k τ^k and its first three derivatives at τ [s] into pos, vel [/s],
    acc [/s²], jerk [/s³] (N,); ``c``: (6, N) coefficients, row k the τ^k term's."""
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    t5 = t4 * tau
    for j in range(c.shape[1]):
        c0, c1, c2, c3, c4, c5 = c[0, j], c[1, j], c[2, j], c[3, j], c[4, j], c[5, j]
        pos[j] = c0 + tau * c1 + t2 * c2 + t3 * c3 + t4 * c4 + t5 * c5
        vel[j] = c1 + 2.0 * tau * c2 + 3.0 * t2 * c3 + 4.0 * t3 * c4 + 5.0 * t4 * c5
        acc[j] = 2.0 * c2 + 6.0 * tau * c3 + 12.0 * t2 * c4 + 20.0 * t3 * c5
        jerk[j] = 6.0 * c3 + 24.0 * tau * c4 + 60.0 * t2 * c5
