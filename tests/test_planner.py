"""Servo planning (§2.4.2): continuity at the knots, derivatives against finite differences, rest at the ends."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from nasrem.errors import ConfigError
from nasrem.td.planner import CartesianTrajectory, JointTrajectory
from nasrem.wm.representations import rpy_to_matrix

WAYPOINTS = [
    [0.0, -0.5, 0.5],
    [1.2, 0.3, -0.6],  # every joint passes through (same direction on both sides)
    [1.5, 0.6, -1.2],  # every joint turns back here
    [0.4, -0.2, 0.2],  # every joint passes through
    [0.0, -0.5, 0.5],
]
SEGMENTS = [2.0, 1.5, 2.5, 1.0]
DWELL = 0.5
KNOTS = DWELL + np.concatenate([[0.0], np.cumsum(SEGMENTS)])

POSES = [
    [0.45, 0.15, 0.55, np.pi, 0.0, 0.0],
    [0.45, -0.15, 0.55, np.pi, 0.0, 0.3],
    [0.35, -0.15, 0.75, 2.9, 0.2, 0.3],
]


def states(traj: JointTrajectory, t: float) -> np.ndarray:
    traj.sample(t)
    return np.vstack([traj.pos, traj.vel, traj.acc, traj.jerk]).copy()


@pytest.fixture
def joint():
    return JointTrajectory(WAYPOINTS, SEGMENTS, DWELL)


def test_passes_through_the_waypoints_at_the_knots(joint):
    for t, wp in zip(KNOTS, WAYPOINTS, strict=True):
        joint.sample(t)
        assert np.allclose(joint.pos, wp, atol=1e-12)
    assert joint.duration_s == pytest.approx(KNOTS[-1] + DWELL)


@pytest.mark.parametrize("knot", list(KNOTS))
def test_position_velocity_acceleration_are_continuous_at_the_knots(joint, knot):
    eps = 1e-9
    before, after = states(joint, knot - eps), states(joint, knot + eps)
    # p, v, a continuous (jumps of at most their derivative times eps); jerk may jump (quintic segments).
    scale = np.abs(np.vstack([states(joint, knot + d) for d in (-0.01, 0.01)])).max()
    assert np.abs(after[:3] - before[:3]).max() < 1e-6 * max(scale, 1.0)


def test_velocity_is_zero_where_a_joint_turns_back_and_not_where_it_passes(joint):
    joint.sample(KNOTS[2])
    assert np.allclose(joint.vel, 0.0, atol=1e-12)
    for i in (1, 3):
        joint.sample(KNOTS[i])
        slopes = np.diff(np.array(WAYPOINTS)[i - 1 : i + 2], axis=0) / np.array(SEGMENTS)[i - 1 : i + 1, None]
        assert np.allclose(joint.vel, slopes.mean(axis=0), atol=1e-12)  # the mean of the adjacent slopes


def test_no_overshoot_past_a_turning_waypoint(joint):
    t = np.linspace(KNOTS[1], KNOTS[3], 2001)
    pos = np.array([states(joint, ti)[0] for ti in t])
    lo = np.min(WAYPOINTS[1:4], axis=0)
    hi = np.max(WAYPOINTS[1:4], axis=0)
    assert np.all(pos >= lo - 1e-9) and np.all(pos <= hi + 1e-9)


def test_derivatives_match_central_finite_differences(joint):
    rng = np.random.default_rng(0)
    h = 1e-5
    for t in rng.uniform(KNOTS[0] + 1e-3, KNOTS[-1] - 1e-3, 40):
        if np.min(np.abs(KNOTS - t)) < 2 * h:
            continue
        s, sp, sm = states(joint, t), states(joint, t + h), states(joint, t - h)
        fd = (sp - sm) / (2 * h)
        for k in range(3):  # v = dp/dt, a = dv/dt, jerk = da/dt
            assert np.allclose(s[k + 1], fd[k], rtol=1e-5, atol=1e-5 * max(1.0, np.abs(s[k + 1]).max()))


def test_rest_at_both_ends(joint):
    for t in (0.0, DWELL / 2, KNOTS[0], KNOTS[-1], KNOTS[-1] + DWELL, KNOTS[-1] + 100.0):
        s = states(joint, t)
        assert np.allclose(s[1:], 0.0, atol=1e-12), t
    assert np.allclose(states(joint, 0.0)[0], WAYPOINTS[0])
    assert np.allclose(states(joint, 1e3)[0], WAYPOINTS[-1])
    # Rest-to-rest smoothly: velocity and acceleration go to zero at the first and last knots.
    for t in (KNOTS[0] + 1e-6, KNOTS[-1] - 1e-6):
        s = states(joint, t)
        assert np.abs(s[1]).max() < 1e-6 and np.abs(s[2]).max() < 1e-3


def test_a_single_waypoint_is_held():
    traj = JointTrajectory([[0.1, 0.2]], [1.0], 0.5)
    for t in (0.0, 0.7, 5.0):
        s = states(traj, t)
        assert np.allclose(s[0], [0.1, 0.2]) and np.allclose(s[1:], 0.0)


def test_segment_count_mismatch_names_the_key():
    with pytest.raises(ConfigError, match=r"td.trajectory.segment_s: expected 1 or 4 durations, got 2"):
        JointTrajectory(WAYPOINTS, [1.0, 2.0])


def test_sample_writes_into_preallocated_arrays(joint):
    ids = [id(a) for a in (joint.pos, joint.vel, joint.acc, joint.jerk)]
    joint.sample(1.3)
    assert ids == [id(a) for a in (joint.pos, joint.vel, joint.acc, joint.jerk)]


# ---- Cartesian -----------------------------------------------------------------------------------
@pytest.fixture
def cartesian():
    return CartesianTrajectory(POSES, [2.0, 2.5], DWELL)


def cart_knots() -> np.ndarray:
    return DWELL + np.array([0.0, 2.0, 4.5])


def test_cartesian_passes_through_the_waypoint_poses(cartesian):
    for t, p in zip(cart_knots(), POSES, strict=True):
        cartesian.sample(t)
        assert np.allclose(cartesian.T[:3, 3], p[:3], atol=1e-12)
        assert np.allclose(cartesian.T[:3, :3], rpy_to_matrix(*p[3:]), atol=1e-9)
    assert np.allclose(cartesian.start[:3, :3], rpy_to_matrix(*POSES[0][3:]))


def test_cartesian_orientation_stays_a_rotation_and_is_continuous(cartesian):
    prev = None
    for t in np.linspace(0.0, cartesian.duration_s, 1201):
        cartesian.sample(t)
        R = cartesian.T[:3, :3]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        if prev is not None:
            assert np.linalg.norm(pin.log3(R @ prev.T)) < 0.01  # no jumps between 6 ms samples
        prev = R.copy()


def test_cartesian_rates_match_finite_differences(cartesian):
    rng = np.random.default_rng(1)
    h = 1e-5
    knots = cart_knots()
    for t in rng.uniform(knots[0] + 1e-3, knots[-1] - 1e-3, 30):
        if np.min(np.abs(knots - t)) < 2 * h:
            continue
        cartesian.sample(t + h)
        Tp, twist_p = cartesian.T.copy(), cartesian.twist.copy()
        cartesian.sample(t - h)
        Tm, twist_m = cartesian.T.copy(), cartesian.twist.copy()
        cartesian.sample(t)
        v_fd = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        w_fd = pin.log3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)  # Ṙ Rᵀ = [ω]×, world axes
        assert np.allclose(cartesian.twist[:3], v_fd, atol=1e-6)
        assert np.allclose(cartesian.twist[3:], w_fd, atol=1e-6)
        assert np.allclose(cartesian.accel, (twist_p - twist_m) / (2 * h), atol=1e-5)


def test_cartesian_rest_at_the_ends_and_at_each_orientation_waypoint(cartesian):
    for t in (0.0, cart_knots()[0], cart_knots()[-1], cartesian.duration_s + 1.0):
        cartesian.sample(t)
        assert np.allclose(cartesian.twist, 0.0, atol=1e-12) and np.allclose(cartesian.accel, 0.0, atol=1e-12)
    # The orientation turns rest to rest in each segment, about a fixed axis.
    cartesian.sample(cart_knots()[1] + 1e-9)
    assert np.linalg.norm(cartesian.twist[3:]) < 1e-6
    axes = []
    for t in np.linspace(cart_knots()[0] + 0.1, cart_knots()[1] - 0.1, 5):
        cartesian.sample(t)
        axes.append(cartesian.twist[3:] / np.linalg.norm(cartesian.twist[3:]))
    assert np.allclose(axes, axes[0], atol=1e-12)
