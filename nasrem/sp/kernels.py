"""SP's per-sample arithmetic as compiled kernels (numba): the common case of a servo cycle in one call.

The joint processing's good-sample path is a dozen whole-array numpy operations on N-vectors, each a
Python call that costs more than its arithmetic (0.4-1 µs against a few ns). Here it is one loop
nest over the same arrays, in the same order of operations but one: the sums of z_θ = K θ_m go left to
right, BLAS's in its own order, so where the transmission couples joints the results may differ from
the numpy path's in the last bits (``tests/test_sp_kernels.py`` checks both cases against that path).
``cache=True`` keeps the machine code beside this file: a node process loads it instead of compiling.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi  # as nasrem.wm.actuators converts counts


@njit(cache=True, nogil=True)
def joint_good_sample(
    counts: np.ndarray,
    qd_meas: np.ndarray,
    tau_meas: np.ndarray,
    K: np.ndarray,
    counts_per_rev: float,
    dt: float,
    x: np.ndarray,
    readings: np.ndarray,
    x_pred: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    gain_q: np.ndarray,
    gain_qd: np.ndarray,
    tau: np.ndarray,
    motor: np.ndarray,
) -> bool:
    """One sample through :class:`~nasrem.sp.joint_processing.JointSensoryProcessing` when it is good.

    Args (N joints; the arrays are the processing's own, laid out as it documents):
        counts, qd_meas, tau_meas: the readings: motor encoder counts, θ̇ [rad/s], τ [N m] (N,).
        K: (N, N) the transmission's θ = K θ_m; counts_per_rev: counts per motor revolution.
        dt: the prediction's span [s] (the gap since the last processed sample).
        x: (2, N) the filter state [θ; θ̇], updated only when every reading is believable.
        readings: (5, N) rows ν_θ, z_θ, z_θ̇, τ, ν_θ̇; x_pred: (2, N) the prediction x⁻.
        low, high: (4, N) the bounds of readings rows 0-3 (NaN fails them).
        gain_q, gain_qd: (2, N) what ν_θ and ν_θ̇ add to [θ; θ̇]; tau: (N,) the torque passed on.
        motor: (N,) scratch for the motor angles [rad].

    Returns False, leaving ``x`` and ``tau`` as they were, when a count is not finite or a reading is
    out of its bounds: the caller then takes the per-reason path.
    """
    n = counts.shape[0]
    for j in range(n):
        readings[2, j] = qd_meas[j]
        readings[3, j] = tau_meas[j]
    for j in range(n):
        if not math.isfinite(counts[j]):
            return False
        motor[j] = counts[j] * _TWO_PI / counts_per_rev
    for i in range(n):  # z_θ = K θ_m
        acc = 0.0
        for j in range(n):
            acc += K[i, j] * motor[j]
        readings[1, i] = acc
    for j in range(n):  # x⁻ = [θ + θ̇ dt; θ̇], ν = z - x⁻
        x_pred[0, j] = x[1, j] * dt + x[0, j]
        x_pred[1, j] = x[1, j]
        readings[0, j] = readings[1, j] - x_pred[0, j]
        readings[4, j] = readings[2, j] - x_pred[1, j]
    for r in range(4):
        for j in range(n):
            v = readings[r, j]
            if not (v >= low[r, j] and v <= high[r, j]):
                return False
    for r in range(2):  # x = (x⁻ + [K00; K10] ν_θ) + [K01; K11] ν_θ̇
        for j in range(n):
            x[r, j] = (x_pred[r, j] + readings[0, j] * gain_q[r, j]) + readings[4, j] * gain_qd[r, j]
    for j in range(n):
        tau[j] = readings[3, j]
    return True
