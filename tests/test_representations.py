"""Tests of nasrem.wm.representations: round trips, singular cases, and cross-checks against Pinocchio and
scipy (independent implementations).

Tolerances: TOL = 1e-12 on matrix entries, angles and vector components of quantities of order 1 (a few
hundred ulps of double precision); near-singular cases use the looser bounds stated at each test.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation, Slerp

from nasrem.errors import KinematicsError
from nasrem.wm import representations as rep

TOL = 1e-12
N_SAMPLES = 200
PI = math.pi


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return rep.quat_to_matrix(q / np.linalg.norm(q))


def random_transform(rng: np.random.Generator) -> np.ndarray:
    return rep.make_transform(random_rotation(rng), rng.uniform(-2.0, 2.0, size=3))


def assert_rotation(R: np.ndarray, tol: float = TOL) -> None:
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=tol)
    assert abs(np.linalg.det(R) - 1.0) < tol


# Rotations that exercise the singular branches: identity, half turns about axes (angle π), near π.
SPECIAL_ROTATIONS = [
    np.eye(3),
    rep.rotx(PI),
    rep.roty(PI),
    rep.rotz(PI),
    rep.angle_axis_to_matrix([1.0, 1.0, 0.0], PI),
    rep.angle_axis_to_matrix([1.0, -2.0, 3.0], PI),
    rep.angle_axis_to_matrix([0.3, -0.2, 0.9], PI - 1e-9),
    rep.angle_axis_to_matrix([0.3, -0.2, 0.9], PI - 1e-5),
    rep.angle_axis_to_matrix([0.3, -0.2, 0.9], 1e-9),
    rep.angle_axis_to_matrix([-0.5, 0.1, 0.2], PI / 2),
    rep.rpy_to_matrix(0.3, PI / 2, -1.1),
    rep.rpy_to_matrix(-2.0, -PI / 2, 0.4),
]


# ------------------------------------------------------------------------------------------------
# Elementary rotations
# ------------------------------------------------------------------------------------------------


def test_elementary_rotations_against_pinocchio_and_orthonormal(rng: np.random.Generator) -> None:
    for angle in rng.uniform(-2 * PI, 2 * PI, size=20):
        for fn, axis in ((rep.rotx, [1, 0, 0]), (rep.roty, [0, 1, 0]), (rep.rotz, [0, 0, 1])):
            R = fn(angle)
            assert_rotation(R)
            np.testing.assert_allclose(R, pin.exp3(angle * np.array(axis, dtype=float)), atol=TOL)


def test_out_parameter_writes_in_place_including_views() -> None:
    T = np.zeros((4, 4))
    R = rep.rotz(0.5, out=T[:3, :3])
    assert R.base is T
    np.testing.assert_allclose(T[:3, :3], rep.rotz(0.5), atol=0)
    buf = np.empty(3)
    assert rep.matrix_to_rpy(rep.rotx(0.2), out=buf) is buf
    q = np.empty(4)
    assert rep.matrix_to_quat(np.eye(3), out=q) is q


def test_skew_is_cross_product(rng: np.random.Generator) -> None:
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(rep.skew(a) @ b, np.cross(a, b), atol=TOL)


# ------------------------------------------------------------------------------------------------
# Roll-pitch-yaw and Euler angles
# ------------------------------------------------------------------------------------------------


def test_rpy_is_rz_ry_rx_and_matches_pinocchio_and_scipy(rng: np.random.Generator) -> None:
    for _ in range(N_SAMPLES):
        r, p, y = rng.uniform(-PI, PI), rng.uniform(-PI / 2, PI / 2), rng.uniform(-PI, PI)
        R = rep.rpy_to_matrix(r, p, y)
        assert_rotation(R)
        np.testing.assert_allclose(R, rep.rotz(y) @ rep.roty(p) @ rep.rotx(r), atol=TOL)
        np.testing.assert_allclose(R, pin.rpy.rpyToMatrix(r, p, y), atol=TOL)
        np.testing.assert_allclose(R, Rotation.from_euler("xyz", [r, p, y]).as_matrix(), atol=TOL)  # extrinsic


def test_rpy_round_trip_random(rng: np.random.Generator) -> None:
    for _ in range(N_SAMPLES):
        rpy = np.array([rng.uniform(-PI, PI), rng.uniform(-PI / 2, PI / 2), rng.uniform(-PI, PI)])
        R = rep.rpy_to_matrix(*rpy)
        back = rep.matrix_to_rpy(R)
        np.testing.assert_allclose(back, rpy, atol=1e-10)  # angles: conditioning 1/cos(pitch)
        np.testing.assert_allclose(rep.rpy_to_matrix(*back), R, atol=TOL)
        np.testing.assert_allclose(back, pin.rpy.matrixToRpy(R), atol=1e-10)


def test_matrix_to_rpy_reproduces_any_rotation(rng: np.random.Generator) -> None:
    for R in [random_rotation(rng) for _ in range(N_SAMPLES)] + SPECIAL_ROTATIONS:
        roll, pitch, yaw = rep.matrix_to_rpy(R)
        assert -PI / 2 <= pitch <= PI / 2
        np.testing.assert_allclose(rep.rpy_to_matrix(roll, pitch, yaw), R, atol=TOL)


@pytest.mark.parametrize("pitch", [PI / 2, -PI / 2])
def test_rpy_gimbal_lock_sets_yaw_zero(pitch: float) -> None:
    roll, yaw = 0.7, -1.2
    R = rep.rpy_to_matrix(roll, pitch, yaw)
    r2, p2, y2 = rep.matrix_to_rpy(R)
    assert y2 == 0.0
    assert abs(p2 - pitch) < 1e-8  # pitch near ±π/2 is defined by sqrt of a rounding-level quantity
    # Only roll - yaw (pitch = +π/2) or roll + yaw (pitch = -π/2) is defined.
    expected = roll - yaw if pitch > 0 else roll + yaw
    assert abs(math.remainder(r2 - expected, 2 * PI)) < TOL
    np.testing.assert_allclose(rep.rpy_to_matrix(r2, p2, y2), R, atol=TOL)


def test_rpy_near_gimbal_lock_still_reproduces_matrix() -> None:
    for eps in (1e-6, 1e-9, 1e-11, 1e-13):
        R = rep.rpy_to_matrix(0.4, PI / 2 - eps, 2.5)
        np.testing.assert_allclose(rep.rpy_to_matrix(*rep.matrix_to_rpy(R)), R, atol=TOL)


def test_euler_zyx_equals_rpy_with_reordered_angles(rng: np.random.Generator) -> None:
    for _ in range(50):
        a, b, g = rng.uniform(-PI, PI, size=3)
        R = rep.euler_zyx_to_matrix(a, b, g)
        np.testing.assert_allclose(R, rep.rpy_to_matrix(g, b, a), atol=0)
        # Moving axes: Rz(α), then about the new y, then about the newest x (scipy's intrinsic "ZYX").
        np.testing.assert_allclose(R, Rotation.from_euler("ZYX", [a, b, g]).as_matrix(), atol=TOL)
        zyx = rep.matrix_to_euler_zyx(R)
        np.testing.assert_allclose(rep.euler_zyx_to_matrix(*zyx), R, atol=TOL)
        np.testing.assert_allclose(zyx, rep.matrix_to_rpy(R)[::-1], atol=0)


def test_euler_zyx_gimbal_lock_first_angle_zero() -> None:
    R = rep.euler_zyx_to_matrix(0.3, PI / 2, 0.9)
    a, b, g = rep.matrix_to_euler_zyx(R)
    assert a == 0.0
    np.testing.assert_allclose(rep.euler_zyx_to_matrix(a, b, g), R, atol=TOL)


def test_euler_zyz_matches_scipy_and_round_trips(rng: np.random.Generator) -> None:
    for _ in range(N_SAMPLES):
        a, g = rng.uniform(-PI, PI, size=2)
        b = rng.uniform(0.0, PI)
        R = rep.euler_zyz_to_matrix(a, b, g)
        assert_rotation(R)
        np.testing.assert_allclose(R, rep.rotz(a) @ rep.roty(b) @ rep.rotz(g), atol=TOL)
        np.testing.assert_allclose(R, Rotation.from_euler("ZYZ", [a, b, g]).as_matrix(), atol=TOL)
        back = rep.matrix_to_euler_zyz(R)
        np.testing.assert_allclose(back, [a, b, g], atol=1e-10)
    for R in [random_rotation(rng) for _ in range(N_SAMPLES)] + SPECIAL_ROTATIONS:
        a, b, g = rep.matrix_to_euler_zyz(R)
        assert 0.0 <= b <= PI
        np.testing.assert_allclose(rep.euler_zyz_to_matrix(a, b, g), R, atol=TOL)


@pytest.mark.parametrize("beta", [0.0, PI])
def test_euler_zyz_gimbal_lock_sets_alpha_zero(beta: float) -> None:
    alpha, gamma = 1.1, -0.4
    R = rep.euler_zyz_to_matrix(alpha, beta, gamma)
    a2, b2, g2 = rep.matrix_to_euler_zyz(R)
    assert a2 == 0.0
    assert abs(b2 - beta) < TOL
    expected = alpha + gamma if beta == 0.0 else gamma - alpha
    assert abs(math.remainder(g2 - expected, 2 * PI)) < TOL
    np.testing.assert_allclose(rep.euler_zyz_to_matrix(a2, b2, g2), R, atol=TOL)


# ------------------------------------------------------------------------------------------------
# Angle-axis and rotation vector
# ------------------------------------------------------------------------------------------------


def test_angle_axis_matches_pinocchio_and_round_trips(rng: np.random.Generator) -> None:
    for _ in range(N_SAMPLES):
        k = rng.normal(size=3)
        k /= np.linalg.norm(k)
        theta = rng.uniform(0.0, PI)
        R = rep.angle_axis_to_matrix(k, theta)
        assert_rotation(R)
        np.testing.assert_allclose(R, pin.exp3(theta * k), atol=TOL)
        k2, theta2 = rep.matrix_to_angle_axis(R)
        assert abs(theta2 - theta) < TOL
        np.testing.assert_allclose(k2, k, atol=1e-10)  # axis: conditioning 1/sin θ near 0 and π
        np.testing.assert_allclose(rep.angle_axis_to_matrix(k2, theta2), R, atol=TOL)


def test_angle_axis_axis_is_normalised_and_zero_axis_raises() -> None:
    np.testing.assert_allclose(rep.angle_axis_to_matrix([0, 0, 5.0], 0.3), rep.rotz(0.3), atol=TOL)
    with pytest.raises(KinematicsError):
        rep.angle_axis_to_matrix([0.0, 0.0, 0.0], 1.0)


def test_matrix_to_angle_axis_half_turn_sign_is_deterministic() -> None:
    # rotx(±π) differ only by rounding noise in sin(±π): both report +x.
    for R in (rep.rotx(PI), rep.rotx(-PI)):
        k, theta = rep.matrix_to_angle_axis(R)
        np.testing.assert_allclose(k, [1.0, 0.0, 0.0], atol=TOL)
        assert abs(theta - PI) < TOL


def test_matrix_to_angle_axis_identity() -> None:
    k, theta = rep.matrix_to_angle_axis(np.eye(3))
    assert theta == 0.0
    np.testing.assert_array_equal(k, [1.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3], [-1, -1, -1], [0.2, -0.9, 0.1]]
)
def test_matrix_to_angle_axis_at_pi(axis: list[float]) -> None:
    k = np.array(axis, dtype=float) / np.linalg.norm(axis)
    R = rep.angle_axis_to_matrix(k, PI)
    k2, theta = rep.matrix_to_angle_axis(R)
    assert abs(theta - PI) < TOL
    assert abs(abs(k2 @ k) - 1.0) < TOL  # ±k: the same rotation
    assert abs(np.linalg.norm(k2) - 1.0) < TOL
    np.testing.assert_allclose(rep.angle_axis_to_matrix(k2, theta), R, atol=TOL)


@pytest.mark.parametrize("delta", [1e-3, 1e-6, 1e-9, 1e-12])
def test_matrix_to_angle_axis_near_pi_keeps_axis_sign(delta: float) -> None:
    k = np.array([0.36, -0.48, 0.8])
    R = rep.angle_axis_to_matrix(k, PI - delta)
    k2, theta = rep.matrix_to_angle_axis(R)
    assert abs(theta - (PI - delta)) < 1e-12
    np.testing.assert_allclose(rep.angle_axis_to_matrix(k2, theta), R, atol=TOL)
    if delta >= 1e-9:  # the sign of k is resolvable while sin θ ≫ rounding
        np.testing.assert_allclose(k2, k, atol=1e-12)


@pytest.mark.parametrize("theta", [1e-3, 1e-8, 1e-12, 1e-15])
def test_matrix_to_angle_axis_small_angles(theta: float) -> None:
    k = np.array([0.36, -0.48, 0.8])
    R = rep.angle_axis_to_matrix(k, theta)
    k2, theta2 = rep.matrix_to_angle_axis(R)
    assert abs(theta2 - theta) < 1e-15
    np.testing.assert_allclose(rep.angle_axis_to_matrix(k2, theta2), R, atol=1e-15)


def test_so3_exp_log_against_pinocchio(rng: np.random.Generator) -> None:
    for _ in range(N_SAMPLES):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, PI - 1e-3) / np.linalg.norm(w)
        R = rep.so3_exp(w)
        assert_rotation(R)
        np.testing.assert_allclose(R, pin.exp3(w), atol=TOL)
        np.testing.assert_allclose(rep.so3_log(R), w, atol=1e-11)
        np.testing.assert_allclose(rep.so3_log(R), pin.log3(R), atol=1e-11)
        np.testing.assert_allclose(rep.so3_log(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-11)


def test_so3_exp_small_and_zero_vectors() -> None:
    np.testing.assert_array_equal(rep.so3_exp(np.zeros(3)), np.eye(3))
    for s in (1e-5, 1e-10, 1e-300):
        w = s * np.array([0.36, -0.48, 0.8])
        R = rep.so3_exp(w)
        np.testing.assert_allclose(R, pin.exp3(w), atol=1e-16)
        if s <= 1e-10:  # second-order terms are below rounding
            np.testing.assert_allclose(R, np.eye(3) + rep.skew(w), atol=1e-16)
        np.testing.assert_allclose(rep.so3_log(R), w, rtol=1e-6, atol=1e-300)


def test_so3_log_is_exp_inverse_on_special_rotations() -> None:
    for R in SPECIAL_ROTATIONS:
        w = rep.so3_log(R)
        assert np.linalg.norm(w) <= PI + TOL
        np.testing.assert_allclose(rep.so3_exp(w), R, atol=TOL)


# ------------------------------------------------------------------------------------------------
# Quaternions (w, x, y, z)
# ------------------------------------------------------------------------------------------------


def test_quaternion_matrix_against_pinocchio(rng: np.random.Generator) -> None:
    for _ in range(N_SAMPLES):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = rep.quat_to_matrix(q)
        assert_rotation(R)
        # pin.Quaternion(w, x, y, z) takes the scalar first; .coeffs() is (x, y, z, w).
        np.testing.assert_allclose(R, pin.Quaternion(*q).toRotationMatrix(), atol=TOL)
        np.testing.assert_allclose(R, Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=TOL)


def test_quat_to_matrix_non_unit_and_zero() -> None:
    q = np.array([1.0, 2.0, -0.5, 0.3])
    np.testing.assert_allclose(rep.quat_to_matrix(3.7 * q), rep.quat_to_matrix(q / np.linalg.norm(q)), atol=TOL)
    with pytest.raises(KinematicsError):
        rep.quat_to_matrix(np.zeros(4))


def test_matrix_to_quat_round_trip_and_hemisphere(rng: np.random.Generator) -> None:
    rotations = [random_rotation(rng) for _ in range(N_SAMPLES)] + SPECIAL_ROTATIONS
    for R in rotations:
        q = rep.matrix_to_quat(R)
        assert abs(np.linalg.norm(q) - 1.0) < TOL
        assert q[0] >= 0.0
        np.testing.assert_allclose(rep.quat_to_matrix(q), R, atol=TOL)
        x, y, z, w = pin.Quaternion(R).coeffs()  # (x, y, z, w)
        qp = np.array([w, x, y, z])
        assert abs(abs(q @ qp) - 1.0) < TOL  # same up to sign
    # Every Shepperd pivot is exercised: w, x, y, z largest.
    for pivot in ([1, 0.1, 0.2, 0.3], [0.1, 1, 0.2, 0.3], [0.1, 0.2, 1, 0.3], [0.1, 0.2, 0.3, 1]):
        qn = np.array(pivot) / np.linalg.norm(pivot)
        np.testing.assert_allclose(rep.matrix_to_quat(rep.quat_to_matrix(qn)), qn, atol=TOL)


def test_quat_multiply_composes_rotations(rng: np.random.Generator) -> None:
    for _ in range(50):
        p, q = rng.normal(size=4), rng.normal(size=4)
        p /= np.linalg.norm(p)
        q /= np.linalg.norm(q)
        pq = rep.quat_multiply(p, q)
        np.testing.assert_allclose(rep.quat_to_matrix(pq), rep.quat_to_matrix(p) @ rep.quat_to_matrix(q), atol=TOL)
        ref = pin.Quaternion(*p) * pin.Quaternion(*q)
        np.testing.assert_allclose(pq, [ref.w, ref.x, ref.y, ref.z], atol=TOL)
        ident = rep.quat_multiply(q, rep.quat_conjugate(q))
        np.testing.assert_allclose(ident, [1.0, 0.0, 0.0, 0.0], atol=TOL)


def test_quat_rotate_is_the_operator_q_v_qconj(rng: np.random.Generator) -> None:
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3)
        r = rep.quat_rotate(q, v)
        np.testing.assert_allclose(r, rep.quat_to_matrix(q) @ v, atol=TOL)
        sandwich = rep.quat_multiply(rep.quat_multiply(q, np.r_[0.0, v]), rep.quat_conjugate(q))
        np.testing.assert_allclose(r, sandwich[1:], atol=TOL)
        assert abs(sandwich[0]) < TOL


def test_quat_slerp_against_scipy_and_endpoints(rng: np.random.Generator) -> None:
    for _ in range(50):
        q0, q1 = rng.normal(size=4), rng.normal(size=4)
        q0 /= np.linalg.norm(q0)
        q1 /= np.linalg.norm(q1)
        np.testing.assert_allclose(rep.quat_slerp(q0, q1, 0.0), q0, atol=TOL)
        end = rep.quat_slerp(q0, q1, 1.0)
        assert abs(abs(end @ q1) - 1.0) < TOL  # ±q1 (shortest path)
        key = Rotation.from_quat(np.stack([q0, q1]), scalar_first=True)
        ref = Slerp([0.0, 1.0], key)
        for t in (0.1, 0.5, 0.77):
            qt = rep.quat_slerp(q0, q1, t)
            assert abs(np.linalg.norm(qt) - 1.0) < TOL
            np.testing.assert_allclose(rep.quat_to_matrix(qt), ref(t).as_matrix(), atol=1e-11)


def test_quat_slerp_uniform_angle_and_nearly_equal_inputs() -> None:
    q0 = rep.matrix_to_quat(np.eye(3))
    axis = np.array([0.36, -0.48, 0.8])
    for total in (2.5, 1e-4, 1e-9):
        q1 = rep.matrix_to_quat(rep.angle_axis_to_matrix(axis, total))
        for t in (0.25, 0.5):
            expected = rep.angle_axis_to_matrix(axis, t * total)
            np.testing.assert_allclose(rep.quat_to_matrix(rep.quat_slerp(q0, q1, t)), expected, atol=TOL)
    np.testing.assert_allclose(rep.quat_slerp(q0, q0, 0.3), q0, atol=0)


# ------------------------------------------------------------------------------------------------
# Homogeneous transforms
# ------------------------------------------------------------------------------------------------


def test_make_and_invert_transform(rng: np.random.Generator) -> None:
    for _ in range(50):
        T = random_transform(rng)
        Ti = rep.invert_transform(T)
        np.testing.assert_allclose(T @ Ti, np.eye(4), atol=TOL)
        np.testing.assert_allclose(Ti, np.linalg.inv(T), atol=TOL)
        np.testing.assert_allclose(Ti, pin.SE3(T).inverse().homogeneous, atol=TOL)
        buf = T.copy()
        rep.invert_transform(buf, out=buf)  # in place
        np.testing.assert_allclose(buf, Ti, atol=0)


def test_transform_from_xyz_rpy() -> None:
    T = rep.transform_from_xyz_rpy([0.1, -0.2, 0.3], [0.4, -0.5, 0.6])
    np.testing.assert_allclose(T[:3, :3], rep.rpy_to_matrix(0.4, -0.5, 0.6), atol=0)
    np.testing.assert_array_equal(T[:3, 3], [0.1, -0.2, 0.3])
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


def test_adjoint_matches_pinocchio_and_maps_twists(rng: np.random.Generator) -> None:
    for _ in range(50):
        T_a_b = random_transform(rng)
        Ad = rep.adjoint(T_a_b)
        np.testing.assert_allclose(Ad, pin.SE3(T_a_b).action, atol=TOL)
        np.testing.assert_allclose(Ad @ rep.adjoint(rep.invert_transform(T_a_b)), np.eye(6), atol=TOL)
        # A twist in b, expressed in a: ω_a = R ω_b, v_a (velocity of the point at a's origin).
        xi_b = rng.normal(size=6)
        xi_a = Ad @ xi_b
        R, p = T_a_b[:3, :3], T_a_b[:3, 3]
        w_a = R @ xi_b[3:]
        v_b_origin_in_a = R @ xi_b[:3]
        np.testing.assert_allclose(xi_a[3:], w_a, atol=TOL)
        np.testing.assert_allclose(xi_a[:3], v_b_origin_in_a + np.cross(w_a, -p), atol=TOL)
    # Composition: Ad(T1 T2) = Ad(T1) Ad(T2).
    T1, T2 = random_transform(rng), random_transform(rng)
    np.testing.assert_allclose(rep.adjoint(T1 @ T2), rep.adjoint(T1) @ rep.adjoint(T2), atol=TOL)


# ------------------------------------------------------------------------------------------------
# Screw coordinates and se(3)
# ------------------------------------------------------------------------------------------------


def check_screw(T: np.ndarray, tol: float = TOL) -> rep.Screw:
    s = rep.transform_to_screw(T)
    assert abs(np.linalg.norm(s.axis) - 1.0) < TOL
    assert 0.0 <= s.angle <= PI + TOL
    assert abs(s.point @ s.axis) < 1e-10 * max(1.0, float(np.linalg.norm(s.point)))  # closest point to origin
    if s.angle > 0.0:
        assert abs(s.pitch * s.angle - s.translation) < TOL * max(1.0, abs(s.translation))
    else:
        assert s.pitch == math.inf
    np.testing.assert_allclose(rep.screw_to_transform(s.axis, s.point, s.angle, s.translation), T, atol=tol)
    return s


def test_screw_round_trip_random(rng: np.random.Generator) -> None:
    for _ in range(N_SAMPLES):
        check_screw(random_transform(rng))


def test_screw_of_known_motion() -> None:
    # Rotate 0.8 rad about the line through (1, 2, 0) along z, rise 0.3 m along it.
    T = rep.screw_to_transform([0, 0, 1], [1.0, 2.0, 5.0], 0.8, 0.3)
    s = check_screw(T)
    np.testing.assert_allclose(s.axis, [0, 0, 1], atol=TOL)
    np.testing.assert_allclose(s.point, [1.0, 2.0, 0.0], atol=TOL)  # the closest point to the origin
    assert abs(s.angle - 0.8) < TOL and abs(s.translation - 0.3) < TOL
    assert abs(s.pitch - 0.3 / 0.8) < TOL
    # Chasles: every point of the axis moves along the axis only.
    for z in (-1.0, 0.0, 4.0):
        x = np.array([1.0, 2.0, z, 1.0])
        np.testing.assert_allclose((T @ x)[:3] - x[:3], [0.0, 0.0, 0.3], atol=TOL)


def test_screw_pure_translation_and_identity() -> None:
    T = rep.make_transform(np.eye(3), [0.3, 0.0, -0.4])
    s = check_screw(T)
    assert s.angle == 0.0 and s.pitch == math.inf and abs(s.translation - 0.5) < TOL
    np.testing.assert_allclose(s.axis, [0.6, 0.0, -0.8], atol=TOL)
    np.testing.assert_array_equal(s.point, np.zeros(3))
    s = check_screw(np.eye(4))
    assert s.angle == 0.0 and s.translation == 0.0 and s.pitch == math.inf
    np.testing.assert_array_equal(s.axis, [1.0, 0.0, 0.0])


def test_screw_half_turn_and_small_rotations(rng: np.random.Generator) -> None:
    for axis in ([1, 0, 0], [0.2, -0.9, 0.1], [1, 1, 1]):
        T = rep.make_transform(rep.angle_axis_to_matrix(axis, PI), rng.normal(size=3))
        s = check_screw(T)
        assert abs(s.angle - PI) < TOL
    # A small rotation with a sideways translation: the axis is far away (|q| ~ |p|/θ), and exact.
    T = rep.make_transform(rep.rotz(1e-6), [0.1, 0.0, 0.0])
    s = check_screw(T, tol=1e-12)
    assert np.linalg.norm(s.point) > 1e4


def test_screw_agrees_with_se3_log(rng: np.random.Generator) -> None:
    for _ in range(50):
        T = random_transform(rng)
        s = rep.transform_to_screw(T)
        xi = rep.se3_log(T)
        w, v = xi[3:], xi[:3]
        np.testing.assert_allclose(w, s.angle * s.axis, atol=1e-11)
        # Twist of a screw: v = -ω × q + h ω.
        np.testing.assert_allclose(v, -np.cross(w, s.point) + s.pitch * w, atol=1e-10)


def test_se3_exp_log_against_pinocchio(rng: np.random.Generator) -> None:
    for _ in range(N_SAMPLES):
        xi = rng.normal(size=6)
        xi[3:] *= rng.uniform(0.0, PI - 1e-3) / np.linalg.norm(xi[3:])
        T = rep.se3_exp(xi)
        assert_rotation(T[:3, :3])
        np.testing.assert_allclose(T, pin.exp6(xi).homogeneous, atol=TOL)
        np.testing.assert_allclose(rep.se3_log(T), xi, atol=1e-10)
        np.testing.assert_allclose(rep.se3_log(T), pin.log6(pin.SE3(T)).vector, atol=1e-10)


def test_se3_exp_log_small_zero_and_half_turn() -> None:
    v = np.array([0.3, -0.1, 0.7])
    np.testing.assert_allclose(rep.se3_exp(np.r_[v, 0.0, 0.0, 0.0]), rep.make_transform(np.eye(3), v), atol=0)
    np.testing.assert_allclose(rep.se3_log(rep.make_transform(np.eye(3), v)), np.r_[v, 0, 0, 0], atol=0)
    for s in (5e-3, 1e-2, 2e-2, 1e-8):  # either side of the series switch
        xi = np.r_[v, s * np.array([0.36, -0.48, 0.8])]
        T = rep.se3_exp(xi)
        np.testing.assert_allclose(T, pin.exp6(xi).homogeneous, atol=TOL)
        np.testing.assert_allclose(rep.se3_log(T), xi, atol=1e-10)
    T = rep.make_transform(rep.rotx(PI), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(rep.se3_exp(rep.se3_log(T)), T, atol=TOL)
