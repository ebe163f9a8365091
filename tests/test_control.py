"""Control laws of §4.3 in closed loop on the model itself (exact model: the designed error dynamics).

The plant is the robot model (``robot.forward_dynamics``, friction included), integrated by RK4 with
the control law evaluated at every stage (continuous-time control), 1 ms steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

import nasrem
from nasrem.wm.control import (
    cartesian_computed_torque,
    computed_torque,
    feedforward_torque,
    orientation_error,
    pd_gravity_torque,
    pd_torque,
    pose_error,
    posture_torque,
    resolved_rate_velocity,
)
from nasrem.wm.dynamics import DynamicsSupport
from nasrem.wm.opspace import OperationalSpaceSupport

DT = 1e-3


def rk4(f, x, t, dt):
    k1 = f(t, x)
    k2 = f(t + dt / 2, x + dt / 2 * k1)
    k3 = f(t + dt / 2, x + dt / 2 * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate(robot, torque, q0, qd0, T, dt=DT, record=None):
    """Integrate θ̈ = FD(θ, θ̇, τ(t, θ, θ̇)); returns times and states (steps+1, 2N), plus ``record`` outputs."""
    n = robot.dof

    def f(t, x):
        q, qd = x[:n], x[n:]
        return np.concatenate([qd, robot.forward_dynamics(q, qd, torque(t, q, qd))])

    x = np.concatenate([q0, qd0])
    steps = round(T / dt)
    xs = [x]
    extra = [record(0.0, x[:n], x[n:])] if record else []
    for k in range(steps):
        x = rk4(f, x, k * dt, dt)
        xs.append(x)
        if record:
            extra.append(record((k + 1) * dt, x[:n], x[n:]))
    return np.arange(steps + 1) * dt, np.array(xs), extra


def sinusoid(q_c, amp, w):
    def traj(t):
        s, c = np.sin(w * t), np.cos(w * t)
        return q_c + amp * s, amp * w * c, -amp * w * w * s

    return traj


@pytest.fixture(scope="module")
def puma():
    return nasrem.load_robot("puma560")


@pytest.fixture(scope="module")
def panda():
    return nasrem.load_robot("panda")


# ---- joint space -----------------------------------------------------------------------------------
def test_computed_torque_error_follows_the_designed_ode(puma):
    """PUMA (with its friction, compensated): e(t) = θ_d - θ solves ë + Kv ė + Kp e = 0 for Kp = ω²,
    Kv = 2ζω (ω = 8 rad/s, ζ = 0.7): |e - e_ode| < 1e-9 rad over 1.5 s, from e0 = 0.1 rad."""
    traj = sinusoid(np.array([0.2, -0.5, 0.3, 0.4, 0.6, 0.1]), np.array([0.3, 0.2, 0.25, 0.5, 0.4, 0.6]), 2.0)
    wn, zeta = 8.0, 0.7
    Kp, Kv = wn * wn, 2 * zeta * wn
    dyn = DynamicsSupport(puma)
    tau = np.zeros(6)

    def torque(t, q, qd):
        q_d, qd_d, qdd_d = traj(t)
        dyn.update(q, qd)
        return computed_torque(dyn.A, dyn.b, dyn.g, q_d - q, qd_d - qd, qdd_d, Kp, Kv, dyn.friction, out=tau)

    e0 = np.array([0.1, -0.1, 0.05, 0.1, -0.08, 0.1])
    q_d0, qd_d0, _ = traj(0.0)
    t, xs, _ = simulate(puma, torque, q_d0 - e0, qd_d0, 1.5)
    e = np.array([traj(tk)[0] for tk in t]) - xs[:, :6]
    ed = np.array([traj(tk)[1] for tk in t]) - xs[:, 6:]
    F = np.array([[0.0, 1.0], [-Kp, -Kv]])
    worst = 0.0
    for j in range(6):
        ode = np.array([sla.expm(F * tk) @ np.array([e0[j], 0.0]) for tk in t[::50]])
        worst = max(worst, np.abs(e[::50, j] - ode[:, 0]).max())
        assert np.abs(e[::50, j] - ode[:, 0]).max() < 1e-9
        assert np.abs(ed[::50, j] - ode[:, 1]).max() < 1e-8
    print(f"computed torque: |e - e_ode| <= {worst:.1e} rad")
    assert np.abs(e[-1]).max() < 1e-3  # decayed by about exp(-ζω t) = 2e-4


def test_feedforward_control_tracks(puma):
    """τ_model(θ_d, θ̇_d, θ̈_d) + Kp e + Kv ė on the exact model: the error decays (|e| < 2e-3 rad after 1.5 s
    from 0.05 rad) and, with τ_model from the desired state, never excites the arm beyond the initial error."""
    traj = sinusoid(np.array([0.0, -0.4, 0.2, 0.0, 0.5, 0.0]), np.array([0.3, 0.2, 0.2, 0.4, 0.3, 0.5]), 1.5)
    A_nominal = np.diag(puma.inertia(traj(0.0)[0]))
    Kp, Kv = 100.0 * A_nominal, 2 * 10.0 * A_nominal  # ω = 10 rad/s on each joint's own inertia
    dyn = DynamicsSupport(puma)

    def torque(t, q, qd):
        q_d, qd_d, qdd_d = traj(t)
        dyn.compute_tau_model(q_d, qd_d, qdd_d)
        return feedforward_torque(dyn.tau_model, q_d - q, qd_d - qd, Kp, Kv)

    e0 = 0.05
    q_d0, qd_d0, _ = traj(0.0)
    t, xs, _ = simulate(puma, torque, q_d0 - e0, qd_d0, 1.5)
    e = np.array([traj(tk)[0] for tk in t]) - xs[:, :6]
    print(f"feedforward: max |e| {np.abs(e).max():.3f} rad, last 0.2 s {np.abs(e[-200:]).max():.1e} rad")
    assert np.abs(e).max() < 1.5 * e0
    assert np.abs(e[-200:]).max() < 2e-3


def test_pd_and_pd_gravity_regulation(panda):
    """Panda (no friction): PD + gravity converges to the goal (|e| < 1e-3 rad after 3 s); plain PD
    settles where Kp e = g(θ), off the goal."""
    goal = np.array([0.3, -0.2, 0.2, -1.8, 0.1, 1.6, 0.5])
    inertia = np.diag(panda.inertia(goal))
    Kp, Kv = inertia * 15.0**2, inertia * 2 * 15.0  # about 15 rad/s per joint, critically damped

    def pdg(t, q, qd):
        return pd_gravity_torque(goal - q, -qd, panda.gravity(q), Kp, Kv)

    def pd(t, q, qd):
        return pd_torque(goal - q, -qd, Kp, Kv)

    q0 = goal + np.array([0.1, -0.1, 0.1, 0.1, -0.1, 0.1, 0.1])
    _, xs, _ = simulate(panda, pdg, q0, np.zeros(7), 3.0)
    assert np.abs(goal - xs[-1, :7]).max() < 1e-3
    _, xs, _ = simulate(panda, pd, q0, np.zeros(7), 3.0)
    q_end = xs[-1, :7]
    assert np.abs(goal - q_end).max() > 1e-2
    assert np.allclose(Kp * (goal - q_end), panda.gravity(q_end), atol=0.05)


# ---- task space ------------------------------------------------------------------------------------
def _circle(T_start, radius, w):
    """Tool position on a circle in the world x-y plane from the start pose, constant orientation."""
    p0, R0 = T_start[:3, 3].copy(), T_start[:3, :3].copy()

    def traj(t):
        s, c = math.sin(w * t), math.cos(w * t)
        T = np.eye(4)
        T[:3, :3] = R0
        T[:3, 3] = p0 + radius * np.array([c - 1.0, s, 0.0])
        xd = np.concatenate([radius * w * np.array([-s, c, 0.0]), np.zeros(3)])
        xdd = np.concatenate([radius * w * w * np.array([-c, -s, 0.0]), np.zeros(3)])
        return T, xd, xdd

    return traj


def _run_cartesian(panda, q0, traj, posture_gain, T=1.5):
    ops = OperationalSpaceSupport(panda)
    wn = 10.0
    Kp, Kv = wn * wn, 2 * wn
    q_rest = q0 + np.array([0.4, 0.0, -0.4, 0.0, 0.3, 0.0, 0.3])  # a different posture to pull toward
    e_x = np.zeros(6)

    def torque(t, q, qd):
        ops.update(q, qd)
        T_d, xd_d, xdd_d = traj(t)
        pose_error(panda.forward_kinematics(q), T_d, out=e_x)
        ed_x = xd_d - ops.J @ qd
        tau0 = posture_torque(q, qd, q_rest, posture_gain, 2 * math.sqrt(posture_gain), A=panda.inertia(q))
        return cartesian_computed_torque(ops.J, ops.Lambda, ops.mu, ops.p, xdd_d, e_x, ed_x, Kp, Kv, ops.N_T, tau0)

    def record(t, q, qd):
        return pose_error(panda.forward_kinematics(q), traj(t)[0]).copy()

    t, xs, errors = simulate(panda, torque, q0, np.zeros(7), T, record=record)
    return t, xs, np.array(errors), (Kp, Kv)


def test_cartesian_computed_torque_tracks_with_designed_error_dynamics(panda):
    """Panda tool on a 5 cm circle, orientation held: the position error follows ë + Kv ė + Kp e = 0
    (ω = 10 rad/s, critically damped; |e - e_ode| < 1e-9 m), orientation error < 1e-6 rad throughout."""
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.8])
    T_start = panda.forward_kinematics(q0)
    traj = _circle(T_start, 0.05, 2.0)
    # start 2 cm off the path: shift the circle, so that e(0) = T_d(0) - T(q0)
    offset = np.array([0.02, -0.01, 0.015])

    def shifted(t):
        T, xd, xdd = traj(t)
        T = T.copy()
        T[:3, 3] += offset
        return T, xd, xdd

    t, _xs, errors, (Kp, Kv) = _run_cartesian(panda, q0, shifted, posture_gain=25.0)
    F = np.array([[0.0, 1.0], [-Kp, -Kv]])
    ed0 = traj(0.0)[1][:3]  # the arm starts at rest: ė(0) = ẋ_d(0)
    worst = 0.0
    for axis in range(3):
        ode = np.array([sla.expm(F * tk) @ np.array([offset[axis], ed0[axis]]) for tk in t[::25]])
        worst = max(worst, np.abs(errors[::25, axis] - ode[:, 0]).max())
        assert np.abs(errors[::25, axis] - ode[:, 0]).max() < 1e-9
    print(f"Cartesian computed torque: |e_x - e_ode| <= {worst:.1e} m")
    assert np.abs(errors[:, 3:]).max() < 1e-6


def test_null_space_posture_torque_does_not_disturb_the_task(panda):
    """Same task with and without the posture torque: identical task errors (< 1e-9), different postures."""
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.8])
    traj = _circle(panda.forward_kinematics(q0), 0.05, 2.0)
    _, xs_with, e_with, _ = _run_cartesian(panda, q0, traj, posture_gain=25.0, T=1.0)
    _, xs_without, e_without, _ = _run_cartesian(panda, q0, traj, posture_gain=0.0, T=1.0)
    print(
        f"null space: task error difference {np.abs(e_with - e_without).max():.1e}, "
        f"posture difference {np.abs(xs_with[-1, :7] - xs_without[-1, :7]).max():.2f} rad"
    )
    assert np.abs(e_with - e_without).max() < 1e-9
    assert np.abs(xs_with[-1, :7] - xs_without[-1, :7]).max() > 0.05


def test_resolved_rate_tracks_a_cartesian_path(panda):
    """θ̇_cmd = J⁺ (ẋ_d + K e_x) integrated to θ_cmd and tracked by a joint PD + gravity: the tool follows
    the 5 cm circle within 1 mm and 2e-3 rad after the first 0.3 s."""
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.8])
    traj = _circle(panda.forward_kinematics(q0), 0.05, 2.0)
    Kp = np.array([900, 900, 900, 900, 300, 300, 100.0])
    Kv = 2 * np.sqrt(Kp * np.array([1.0, 1.0, 0.5, 0.5, 0.1, 0.1, 0.05]))
    K_task = 20.0
    dt = 1e-3
    q, qd = q0.copy(), np.zeros(7)
    q_cmd = q0.copy()
    qd_cmd = np.zeros(7)
    e_x = np.zeros(6)
    errs = []
    for k in range(1500):
        t = k * dt
        T_d, xd_d, _ = traj(t)
        # the kinematics the world model supplies: J and its pseudoinverse at the commanded joints
        J = panda.jacobian(q_cmd)
        pose_error(panda.forward_kinematics(q_cmd), T_d, out=e_x)
        resolved_rate_velocity(np.linalg.pinv(J), xd_d, e_x, K_task, out=qd_cmd)
        q_cmd = q_cmd + dt * qd_cmd
        tau = pd_gravity_torque(q_cmd - q, qd_cmd - qd, panda.gravity(q), Kp, Kv)
        qdd = panda.forward_dynamics(q, qd, tau)
        qd = qd + dt * qdd
        q = q + dt * qd
        errs.append(pose_error(panda.forward_kinematics(q), traj(t + dt)[0]))
    errs_a = np.array(errs[300:])
    print(f"resolved rate: {np.abs(errs_a[:, :3]).max() * 1e3:.2f} mm, {np.abs(errs_a[:, 3:]).max():.1e} rad")
    assert np.abs(errs_a[:, :3]).max() < 1e-3
    assert np.abs(errs_a[:, 3:]).max() < 2e-3


# ---- orientation error ----------------------------------------------------------------------------
def _rot(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


@pytest.mark.parametrize("angle", [1e-4, 0.3, 1.5, 2.5])
def test_orientation_error_log_and_cross(angle):
    """R_d = Rot(k, θ) R: log gives θ k, cross gives sin θ k (world axes)."""
    rng = np.random.default_rng(7)
    R = _rot(rng.normal(size=3), 0.7)
    k = rng.normal(size=3)
    k /= np.linalg.norm(k)
    R_d = _rot(k, angle) @ R
    assert np.allclose(orientation_error(R, R_d), angle * k, atol=1e-12)
    assert np.allclose(orientation_error(R, R_d, method="cross"), math.sin(angle) * k, atol=1e-12)
    assert np.allclose(orientation_error(R, R), 0.0, atol=1e-15)
    with pytest.raises(ValueError, match="'log' or 'cross'"):
        orientation_error(R, R_d, method="quat")
    T, T_d = np.eye(4), np.eye(4)
    T[:3, :3], T_d[:3, :3] = R, R_d
    T_d[:3, 3] = (0.1, -0.2, 0.3)
    e_world = pose_error(T, T_d)
    assert np.allclose(e_world, np.concatenate([T_d[:3, 3], angle * k]), atol=1e-12)
    e_tool = pose_error(T, T_d, axes="end_effector")
    assert np.allclose(e_tool, np.concatenate([R.T @ e_world[:3], R.T @ e_world[3:]]), atol=1e-12)


def test_gain_forms_and_argument_checks():
    e, ed = np.array([1.0, 2.0]), np.array([0.5, -1.0])
    assert np.allclose(pd_torque(e, ed, 2.0, 3.0), 2 * e + 3 * ed)
    assert np.allclose(pd_torque(e, ed, np.array([1.0, 2.0]), np.array([3.0, 4.0])), [1 + 1.5, 4 - 4])
    K = np.array([[1.0, 1.0], [0.0, 2.0]])
    assert np.allclose(pd_torque(e, ed, K, K), K @ e + K @ ed)
    out = np.zeros(2)
    assert pd_torque(e, ed, 1.0, 1.0, out=out) is out
    J = np.eye(2)
    with pytest.raises(ValueError, match="needs both N_T and tau_posture"):
        cartesian_computed_torque(J, J, e, e, e, e, e, 1.0, 1.0, N_T=J)
