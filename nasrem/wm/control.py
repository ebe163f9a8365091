"""Control support (NIST TN 1258 §4.3): the control laws the executor builds from World Modeling terms.

Pure functions over numpy arrays; each writes its result into ``out`` when given (preallocated by the
caller) and returns it. Gains ``Kp``, ``Kv`` may be scalars, (n,) diagonals or (n, n)
matrices. Errors are desired minus actual: e = θ_d - θ, ė = θ̇_d - θ̇ (joint space), e_x, ė_x (task).

- :func:`computed_torque`: joint-space computed torque [LUH85, SKO86],
  τ = A [Kp e + Kv ė + θ̈_d] + τ_cent + τ_gravity (τ_cent = b = C θ̇), optionally - friction(θ̇).
  On an exact model the error obeys ë + Kv ė + Kp e = 0.
- :func:`feedforward_torque`: τ = τ_model(θ_d, θ̇_d, θ̈_d) + Kp e + Kv ė [ASA83, FIA88]. (The note's
  formula also adds θ̈_d, a torque-acceleration sum that must be a typo: τ_model already contains A θ̈_d.)
- :func:`cartesian_computed_torque`: τ = Jᵀ (Λ (ẍ_d + Kp e_x + Kv ė_x) + μ + p) + Nᵀ τ_posture with the
  operational-space terms A′ = Λ, b′ = μ, g′ = p of :mod:`nasrem.wm.opspace`; the task error then obeys
  ë_x + Kv ė_x + Kp e_x = 0 and the posture torque acts in the null space only.
- :func:`posture_torque`: a joint PD toward a rest posture, τ0 = A (Kp (θ_rest - θ) - Kv θ̇) (or without
  A), to be projected by Nᵀ.
- :func:`pd_torque`, :func:`pd_gravity_torque`: τ = Kp e + Kv ė (+ g).
- :func:`resolved_rate_velocity`: θ̇_cmd = J⁺ (ẋ_d + K e_x), J⁺ any generalized inverse (pseudo-,
  damped or J̄); the executor integrates θ_cmd and tracks it with :func:`pd_gravity_torque`.

Orientation error (:func:`orientation_error`): e_o = log(R_d Rᵀ)^∨, the rotation vector k θ of the
rotation that takes the actual orientation R to the desired R_d, in world axes (for world-frame R, R_d),
so |e_o| = θ ∈ [0, π] and, for small errors, ė_o ≈ ω_d - ω. ``method="cross"`` gives instead
e_o = ½ Σ_i r_i × r_d,i (r_i, r_d,i the columns of R, R_d; Luh, Walker & Paul 1980), = sin θ k, which
agrees to first order and is cheaper but loses gain beyond 90°.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

Gain = float | np.ndarray


def _apply_gain(K: Gain, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out = K x for a scalar, diagonal (n,) or full (n, n) gain."""
    if np.ndim(K) == 2:
        np.matmul(K, x, out=out)
    else:
        np.multiply(K, x, out=out)
    return out


def _out(out: np.ndarray | None, n: int) -> np.ndarray:
    return np.empty(n) if out is None else out


def pd_acceleration(
    e: np.ndarray,
    ed: np.ndarray,
    Kp: Gain,
    Kv: Gain,
    acc_d: np.ndarray | None = None,
    out: np.ndarray | None = None,
    tmp: np.ndarray | None = None,
) -> np.ndarray:
    """The servo acceleration Kp e + Kv ė (+ the desired acceleration) [rad/s² or m/s²].

    ``tmp`` (like ``e``): scratch for Kv ė, so that a caller passing ``out`` and ``tmp`` allocates nothing.
    """
    n = e.shape[0]
    out = _out(out, n)
    _apply_gain(Kp, e, out)
    out += _apply_gain(Kv, ed, _out(tmp, n))
    if acc_d is not None:
        out += acc_d
    return out


def pd_torque(e: np.ndarray, ed: np.ndarray, Kp: Gain, Kv: Gain, out: np.ndarray | None = None) -> np.ndarray:
    """τ = Kp e + Kv ė [N m] (Kp [N m/rad], Kv [N m s/rad])."""
    return pd_acceleration(e, ed, Kp, Kv, None, out)


def pd_gravity_torque(
    e: np.ndarray, ed: np.ndarray, g: np.ndarray, Kp: Gain, Kv: Gain, out: np.ndarray | None = None
) -> np.ndarray:
    """τ = Kp e + Kv ė + g(θ) [N m]: PD with gravity compensation."""
    out = pd_acceleration(e, ed, Kp, Kv, None, out)
    out += g
    return out


def computed_torque(
    A: np.ndarray,
    b: np.ndarray,
    g: np.ndarray,
    e: np.ndarray,
    ed: np.ndarray,
    qdd_d: np.ndarray,
    Kp: Gain,
    Kv: Gain,
    friction: np.ndarray | None = None,
    out: np.ndarray | None = None,
    work: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Joint-space computed torque τ = A [Kp e + Kv ė + θ̈_d] + b + g [- friction] [N m] (§4.3).

    ``A`` (N,N) [kg m²], ``b`` = C θ̇ and ``g`` (N,) [N m] at the measured state; ``friction`` the friction
    torque acting on the joints at θ̇ (it is compensated by subtracting it). Gains in [1/s²], [1/s].
    ``work``: two scratch arrays (N,), so that a caller passing ``out`` and ``work`` allocates nothing.
    """
    n = b.shape[0]
    out = _out(out, n)
    v_buf, tmp = (np.empty(n), None) if work is None else work
    v = pd_acceleration(e, ed, Kp, Kv, qdd_d, v_buf, tmp)
    np.dot(A, v, out=out)
    out += b
    out += g
    if friction is not None:
        out -= friction
    return out


def feedforward_torque(
    tau_model: np.ndarray, e: np.ndarray, ed: np.ndarray, Kp: Gain, Kv: Gain, out: np.ndarray | None = None
) -> np.ndarray:
    """Feedforward control τ = τ_model(θ_d, θ̇_d, θ̈_d) + Kp e + Kv ė [N m] (§4.3, fig. 8).

    ``tau_model`` from :meth:`nasrem.wm.dynamics.DynamicsSupport.compute_tau_model`; gains in torque
    units ([N m/rad], [N m s/rad]), since no inertia multiplies the servo terms here.
    """
    out = pd_acceleration(e, ed, Kp, Kv, None, out)
    out += tau_model
    return out


def cartesian_computed_torque(
    J: np.ndarray,
    Lambda: np.ndarray,
    mu: np.ndarray,
    p: np.ndarray,
    xdd_d: np.ndarray,
    e_x: np.ndarray,
    ed_x: np.ndarray,
    Kp: Gain,
    Kv: Gain,
    N_T: np.ndarray | None = None,
    tau_posture: np.ndarray | None = None,
    out: np.ndarray | None = None,
    work: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Cartesian (operational-space) computed torque [N m] (§4.3, Khatib 1987):

    τ = Jᵀ (Λ (ẍ_d + Kp e_x + Kv ė_x) + μ + p) + Nᵀ τ_posture.

    ``J`` (k,N) task Jacobian, ``Lambda`` = A′ (k,k), ``mu`` = b′, ``p`` = g′ (k,) in the same C_z;
    ``e_x`` (k,) e.g. :func:`pose_error`, ``ed_x`` = ẋ_d - J θ̇. ``N_T`` (N,N) = (I - J̄ J)ᵀ and
    ``tau_posture`` (N,) together add a null-space torque (both or neither). ``work``: scratch
    arrays (k,), (k,), (k,) and (N,), so that a caller passing ``out`` and ``work`` allocates nothing.
    """
    if (N_T is None) != (tau_posture is None):
        raise ValueError("a null-space posture torque needs both N_T and tau_posture")
    k, n = J.shape
    out = _out(out, n)
    a, tmp, F, tmp_n = (np.empty(k), None, np.empty(k), np.empty(n)) if work is None else work
    pd_acceleration(e_x, ed_x, Kp, Kv, xdd_d, a, tmp)
    np.matmul(Lambda, a, out=F)
    F += mu
    F += p
    np.matmul(J.T, F, out=out)
    if N_T is not None and tau_posture is not None:
        out += np.matmul(N_T, tau_posture, out=tmp_n)
    return out


def posture_torque(
    q: np.ndarray,
    qd: np.ndarray,
    q_rest: np.ndarray,
    Kp: Gain,
    Kv: Gain,
    A: np.ndarray | None = None,
    out: np.ndarray | None = None,
    work: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Joint PD toward a rest posture, τ0 = [A] (Kp (θ_rest - θ) - Kv θ̇) [N m], for Nᵀ τ0.

    With ``A`` the gains are accelerations ([1/s²], [1/s]); without, torques per radian. ``work``: four
    scratch arrays (N,), so that a caller passing ``out`` and ``work`` allocates nothing.
    """
    n = q.shape[0]
    out = _out(out, n)
    e, ed, v_buf, tmp = (np.empty(n), np.empty(n), np.empty(n), None) if work is None else work
    np.subtract(q_rest, q, out=e)
    np.negative(qd, out=ed)
    v = pd_acceleration(e, ed, Kp, Kv, None, v_buf, tmp)
    if A is None:
        np.copyto(out, v)
    else:
        np.matmul(A, v, out=out)
    return out


def resolved_rate_velocity(
    J_inv: np.ndarray, xd_d: np.ndarray, e_x: np.ndarray, K: Gain, out: np.ndarray | None = None
) -> np.ndarray:
    """Resolved-rate command θ̇_cmd = J⁺ (ẋ_d + K e_x) [rad/s] (§4.1.2; Whitney 1969).

    ``J_inv`` (N,k) a generalized inverse of the task Jacobian; ``K`` [1/s] the task-error gain.
    """
    k = xd_d.shape[0]
    v = _apply_gain(K, e_x, np.empty(k))
    v += xd_d
    out = _out(out, J_inv.shape[0])
    np.matmul(J_inv, v, out=out)
    return out


def orientation_error(R: np.ndarray, R_d: np.ndarray, method: str = "log", out: np.ndarray | None = None) -> np.ndarray:
    """Orientation error e_o (3,) [rad] from actual R to desired R_d (3x3 rotations in one frame's axes).

    ``"log"``: e_o = log(R_d Rᵀ)^∨ = θ k; ``"cross"``: e_o = ½ Σ r_i × r_d,i = sin θ k (module docstring).
    """
    out = _out(out, 3)
    if method == "log":
        np.copyto(out, pin.log3(R_d @ R.T))
    elif method == "cross":
        np.copyto(out, 0.5 * np.cross(R.T, R_d.T).sum(axis=0))
    else:
        raise ValueError(f"orientation error method must be 'log' or 'cross', got {method!r}")
    return out


def pose_error(
    T: np.ndarray, T_d: np.ndarray, method: str = "log", axes: str = "world", out: np.ndarray | None = None
) -> np.ndarray:
    """Pose error e_x = [p_d - p; e_o] (6,) [m, rad] between 4x4 world poses T (actual) and T_d (desired).

    ``axes="world"`` expresses both parts in world axes (matching a ``"world"`` task Jacobian);
    ``axes="end_effector"`` in the actual frame's axes (Rᵀ e_x, matching an ``"end_effector"`` one).
    """
    if axes not in ("world", "end_effector"):
        raise ValueError(f"pose error axes must be 'world' or 'end_effector', got {axes!r}")
    out = _out(out, 6)
    np.subtract(T_d[:3, 3], T[:3, 3], out=out[:3])
    orientation_error(T[:3, :3], T_d[:3, :3], method, out[3:])
    if axes == "end_effector":
        R = T[:3, :3]
        out[:3] = R.T @ out[:3]
        out[3:] = R.T @ out[3:]
    return out


def pd_delay_margin_s(kp: Gain, kv: Gain, inertia: Gain = 1.0) -> float:
    """The largest loop delay [s] a PD loop on a mass stays stable with: min over the axes.

    Each axis is ë = -(Kp e + Kv ė)(t - τ) / m, the loop L(s) = (Kv s + Kp) e^{-sτ} / (m s²), with a = Kp/m,
    b = Kv/m (computed torque and the operational-space law: m = 1, their gains are accelerations per
    error; the torque-gain laws: m the axis' inertia [kg m²]). |L(jω_c)| = 1 at ω_c² = (b² + √(b⁴ + 4a²))/2,
    the phase margin there is φ = atan(b ω_c / a), and the loop goes unstable at the delay τ = φ / ω_c.
    """
    a = np.atleast_1d(np.asarray(kp, dtype=float) / np.asarray(inertia, dtype=float))
    b = np.atleast_1d(np.asarray(kv, dtype=float) / np.asarray(inertia, dtype=float))
    a, b = np.broadcast_arrays(a, b)
    wc = np.sqrt((b**2 + np.sqrt(b**4 + 4.0 * a**2)) / 2.0)
    return float(np.min(np.arctan2(b * wc, a) / wc))
