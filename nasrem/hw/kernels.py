"""The simulated arm's per-period arithmetic around MuJoCo as compiled kernels (numba).

Clipping the command to the drives' limits and sensing the joints (the encoders' whole counts, the
velocity and torque readings with their noise, the wrist's true wrench) are about fifteen numpy calls
on N-vectors, each costing more than its arithmetic. Here they are two calls, elementwise in the same
order of operations as those calls: the results are equal to the bit (``tests/test_hw_kernels.py``).
The plant's own kernels: it shares no code with the world model's.

The signatures are declared: the kernels are compiled, or loaded from ``cache=True``'s files beside this
module, when it is first imported (by the fork server, which preloads the node modules).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit("boolean(float64[:], float64[:], float64[:], float64[:])", cache=True, nogil=True)
def clip_command(tau_cmd: np.ndarray, limits: np.ndarray, neg_limits: np.ndarray, applied: np.ndarray) -> bool:
    """applied = τ_cmd clipped to [``neg_limits``, ``limits``] [N m] (NaN stays NaN, as numpy's minimum
    and maximum keep it); True when that changed any entry (a NaN command counts as changed)."""
    changed = False
    for j in range(tau_cmd.shape[0]):
        t = tau_cmd[j]
        lim = limits[j]
        a = lim if t > lim else t
        a = neg_limits[j] if a < neg_limits[j] else a
        applied[j] = a
        if a != t:
            changed = True
    return changed


@njit(
    "void(float64[:], float64[:], int64[:], float64[:], float64[:], boolean, float64[:], float64, float64,"
    " float64[:], float64[:], float64[:], float64[:], float64[:])",
    cache=True,
    nogil=True,
)
def sense_joints(
    q_motor: np.ndarray,
    counts_per_rad: np.ndarray,
    counts: np.ndarray,
    qvel: np.ndarray,
    actuator_force: np.ndarray,
    noisy: bool,
    noise: np.ndarray,
    velocity_std: float,
    torque_std: float,
    qd_meas: np.ndarray,
    tau_meas: np.ndarray,
    force: np.ndarray,
    torque: np.ndarray,
    wrench_true: np.ndarray,
) -> None:
    """One sample's joint readings and the wrist's true wrench.

    Args (N joints): q_motor: the joint angles on the motors' side [rad] (N,); counts_per_rad: G cpr / 2π
    (N,); counts: the encoders' whole counts, round half to even (N,); qvel, actuator_force: MuJoCo's θ̇
    [rad/s] and actuator torque [N m]; noisy: add ``noise`` (one standard-normal row, at least 2N long:
    velocity then torque) times the standard deviations; qd_meas, tau_meas: the readings (N,); force,
    torque: MuJoCo's force/torque sensors (3,) into ``wrench_true`` [f; m] (6,).
    """
    n = q_motor.shape[0]
    for j in range(n):
        counts[j] = np.int64(np.rint(q_motor[j] * counts_per_rad[j]))
    if noisy:
        for j in range(n):
            qd_meas[j] = qvel[j] + noise[j] * velocity_std
            tau_meas[j] = actuator_force[j] + noise[n + j] * torque_std
    else:
        for j in range(n):
            qd_meas[j] = qvel[j]
            tau_meas[j] = actuator_force[j]
    for i in range(3):
        wrench_true[i] = force[i]
        wrench_true[3 + i] = torque[i]
