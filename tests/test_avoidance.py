"""Local obstacle avoidance (NIST TN 1258 §4.3, FIRAS): range, direction, gradient and a closed loop."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import nasrem
from nasrem.wm.avoidance import ObstacleAvoidance, Sphere, firas_force, firas_potential

# The PUMA's forearm sweeps through this sphere when joint 1 turns from 0 to 1.2 rad.
Q_START = np.array([0.0, -0.3, 0.2, 0.0, 0.5, 0.0])
Q_GOAL = np.array([1.2, -0.3, 0.2, 0.0, 0.5, 0.0])
SPHERE = Sphere((0.46, 0.13, 0.76), 0.08)


@pytest.fixture(scope="module")
def puma():
    return nasrem.load_robot("puma560")


def test_firas_force_is_minus_the_potential_gradient():
    eta, rho0 = 2e-3, 0.2
    for rho in (0.01, 0.05, 0.15, 0.199):
        h = 1e-7
        dU = (firas_potential(rho + h, eta, rho0) - firas_potential(rho - h, eta, rho0)) / (2 * h)
        assert firas_force(rho, eta, rho0) == pytest.approx(-dU, rel=1e-6)
    assert firas_force(0.2, eta, rho0) == 0.0 and firas_potential(0.2, eta, rho0) == 0.0
    assert firas_force(0.25, eta, rho0) == 0.0 and firas_potential(0.25, eta, rho0) == 0.0


def test_zero_beyond_rho0(puma):
    """With every link farther than ρ0 from the sphere the torque is exactly zero."""
    avd = ObstacleAvoidance(puma, [Sphere((-1.0, -1.0, 0.3), 0.1)], eta=1e-3, rho0_m=0.2)
    tau = avd.compute(Q_START)
    assert avd.min_distance_m > 0.2
    assert np.array_equal(tau, np.zeros(6))
    assert avd.active_points == 0
    empty = ObstacleAvoidance(puma)
    assert np.array_equal(empty.compute(Q_START), np.zeros(6))
    assert empty.min_distance_m == math.inf and empty.closest_link == 0


def test_distance_and_closest_link(puma):
    """Distance to a sphere set on the forearm's line: closest link is the forearm (link 4)."""
    poses = puma.frame_poses(Q_START)
    elbow, wrist = poses["link3"][:3, 3], poses["link4"][:3, 3]
    mid = 0.5 * (elbow + wrist)
    normal = np.cross(wrist - elbow, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    centre = mid + 0.15 * normal
    avd = ObstacleAvoidance(puma, [Sphere(tuple(centre), 0.05)], points_per_link=8, rho0_m=0.3)
    avd.compute(Q_START)
    assert avd.closest_link == 4
    assert avd.min_distance_m == pytest.approx(0.10, abs=0.005)  # 15 cm to the centre, 5 cm radius, 8 points
    assert np.any(avd.tau != 0)


def test_torque_is_minus_the_potential_gradient_in_joint_space(puma):
    """Without inertia weighting, τ_avd = -∂U/∂θ (central differences, rel. 1e-5); two spheres, points on
    several links."""
    avd = ObstacleAvoidance(
        puma, [SPHERE, Sphere((0.2, 0.1, 0.45), 0.05)], eta=1e-3, rho0_m=0.3, inertia_weighted=False
    )
    rng = np.random.default_rng(0)
    tested = 0
    while tested < 4:
        q = Q_START + rng.uniform(-0.3, 0.3, 6) + np.array([0.2, 0, 0, 0, 0, 0])
        tau = avd.compute(q).copy()
        if not 0.01 < avd.min_distance_m < 0.2:  # some points in range, none inside (ρ floored there)
            continue
        tested += 1
        assert avd.active_points > 0
        h = 1e-6
        grad = np.array([(avd.potential(q + h * e) - avd.potential(q - h * e)) / (2 * h) for e in np.eye(6)])
        assert np.allclose(tau, -grad, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(tau).max()))


def test_point_jacobians_match_pinocchio_frames(puma):
    """The lever-arm-shifted joint Jacobian of each sample point equals Pinocchio's frame Jacobian of a
    frame placed there (1e-12)."""
    avd = ObstacleAvoidance(puma, [SPHERE], rho0_m=10.0)  # every point active
    q = Q_START + 0.3
    avd.compute(q)
    model = pin.Model(puma.model)
    data0 = puma.model.createData()
    pin.forwardKinematics(puma.model, data0, q)
    pin.computeJointJacobians(puma.model, data0, q)
    ids = []
    for j, p_local in zip(avd.point_joint, avd.point_local_m, strict=True):
        ids.append(
            model.addFrame(pin.Frame(f"pt{len(ids)}", int(j), pin.SE3(np.eye(3), p_local), pin.FrameType.OP_FRAME))
        )
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    for idx, fid in enumerate(ids):
        J_ref = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        j = int(avd.point_joint[idx])
        J6 = pin.getJointJacobian(puma.model, data0, j, pin.LOCAL_WORLD_ALIGNED)
        r = avd.points_m[idx] - data0.oMi[j].translation
        J_p = J6[:3] + np.cross(J6[3:].T, r).T
        assert np.allclose(J_p, J_ref, atol=1e-12)
        assert np.allclose(avd.points_m[idx], data.oMf[fid].translation, atol=1e-12)


def test_power_of_a_motion_toward_the_obstacle_is_negative(puma):
    """τ_avd · θ̇ < 0 for the dynamically consistent motion of the closest point toward the sphere, and the
    closest point's acceleration under τ_avd alone points away from it."""
    avd = ObstacleAvoidance(puma, [SPHERE], eta=1e-3, rho0_m=0.2)
    q = Q_START.copy()
    for q1 in (0.15, 0.25, 0.35):  # 13, 8 and 4 cm from the sphere
        q[0] = q1
        tau = avd.compute(q)
        assert 0 < avd.min_distance_m < 0.2
        n = avd.closest_point_m - np.asarray(SPHERE.centre_m)
        n /= np.linalg.norm(n)
        j = avd.closest_link
        data = puma.model.createData()
        pin.computeJointJacobians(puma.model, data, q)
        J6 = pin.getJointJacobian(puma.model, data, j, pin.LOCAL_WORLD_ALIGNED)
        r = avd.closest_point_m - data.oMi[j].translation
        J_p = J6[:3] + np.cross(J6[3:].T, r).T
        A_inv = np.linalg.inv(puma.inertia(q))
        qd_toward = A_inv @ J_p.T @ (-n)  # J_p θ̇ = -S_p n: moves the point toward the centre
        assert (J_p @ qd_toward) @ n < 0
        assert tau @ qd_toward < 0
        assert (J_p @ (A_inv @ tau)) @ n > 0


@pytest.mark.parametrize("with_avoidance", [False, True])
def test_closed_loop_stays_out_of_the_sphere(puma, with_avoidance):
    """PUMA under PD + gravity toward a goal behind the sphere (1 ms semi-implicit Euler on the model, 2 s):
    without τ_avd the forearm passes through it (ρ < -5 cm); with τ_avd it keeps ρ > 1 cm."""
    avd = ObstacleAvoidance(puma, [SPHERE], eta=1e-3, rho0_m=0.2)
    Kp = np.array([150, 300, 150, 20, 20, 10.0])
    Kv = 2 * np.sqrt(Kp * np.array([4, 6, 2, 0.3, 0.3, 0.2]))
    q, qd = Q_START.copy(), np.zeros(6)
    dt, closest = 1e-3, math.inf
    links = set()
    for _ in range(2000):
        tau = Kp * (Q_GOAL - q) - Kv * qd + puma.gravity(q)
        tau_avd = avd.compute(q)
        closest = min(closest, avd.min_distance_m)
        if avd.min_distance_m < 0.2:
            links.add(avd.closest_link)
        if with_avoidance:
            tau = tau + tau_avd
        qd = qd + dt * puma.forward_dynamics(q, qd, tau)
        q = q + dt * qd
    print(f"avoidance={with_avoidance}: closest approach {closest * 100:.1f} cm, links near {sorted(links)}")
    if with_avoidance:
        assert closest > 0.01
    else:
        assert closest < -0.05
    assert 4 in links  # the forearm is what comes near


def test_bad_inputs_name_what_is_wrong(puma):
    with pytest.raises(ValueError, match="radius_m must be finite and >= 0"):
        Sphere((0, 0, 0), -1.0)
    with pytest.raises(ValueError, match="centre_m must be 3 finite numbers"):
        Sphere((0, 0), 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="eta must be finite and > 0"):
        ObstacleAvoidance(puma, eta=0.0)
    with pytest.raises(ValueError, match="rho0_m must be finite and > 0"):
        ObstacleAvoidance(puma, rho0_m=-0.1)
    with pytest.raises(TypeError, match="obstacle 0: expected a Sphere"):
        ObstacleAvoidance(puma, [((0, 0, 0), 0.1)])  # type: ignore[list-item]
    with pytest.raises(ValueError, match=r"q: expected a joint vector of shape \(6,\)"):
        ObstacleAvoidance(puma).compute(np.zeros(7))
