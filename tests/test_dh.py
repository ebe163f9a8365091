"""Tests of nasrem.wm.dh: the DH matrices against their definitions and the note's printed form, chains
against Pinocchio and closed forms, and the Whitney-Lozinski / S-model properties of §4.1.1 and §5.1.

Tolerance: TOL = 1e-12 on matrix entries (lengths of order 1 m).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from nasrem.errors import ConfigError
from nasrem.wm import dh
from nasrem.wm import representations as rep

TOL = 1e-12
PI = math.pi

# Parameter tables from /work/shared/reference/robot-parameters.md: rows (a, alpha, d, theta offset).
PUMA560 = np.array(
    [
        [0.0, 1.5708, 0.67183, 0.0],
        [0.4318, 0.0, 0.0, 0.0],
        [0.0203, -1.5708, 0.15005, 0.0],
        [0.0, 1.5708, 0.4318, 0.0],
        [0.0, -1.5708, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
    ]
)
STANFORD = np.array(
    [
        [0.0, -1.5708, 0.412, 0.0],
        [0.0, 1.5708, 0.154, 0.0],
        [0.0203, 0.0, 0.0, 0.0],
        [0.0, -1.5708, 0.0, 0.0],
        [0.0, 1.5708, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
    ]
)
STANFORD_TYPES = ["revolute", "revolute", "prismatic", "revolute", "revolute", "revolute"]
PANDA = np.array(
    [
        [0.0, 0.0, 0.333, 0.0],
        [0.0, -1.5708, 0.0, 0.0],
        [0.0, 1.5708, 0.316, 0.0],
        [0.0825, 1.5708, 0.0, 0.0],
        [-0.0825, -1.5708, 0.384, 0.0],
        [0.0, 1.5708, 0.0, 0.0],
        [0.088, 1.5708, 0.107, 0.0],
    ]
)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(19550601)


def trans(x: float, y: float, z: float) -> np.ndarray:
    return rep.make_transform(np.eye(3), [x, y, z])


def rot4(R: np.ndarray) -> np.ndarray:
    return rep.make_transform(R, np.zeros(3))


# ------------------------------------------------------------------------------------------------
# The link matrices
# ------------------------------------------------------------------------------------------------


def test_dh_standard_is_rz_tz_tx_rx(rng: np.random.Generator) -> None:
    for a, alpha, d, theta in rng.uniform(-3.0, 3.0, size=(50, 4)):
        expected = rot4(rep.rotz(theta)) @ trans(0, 0, d) @ trans(a, 0, 0) @ rot4(rep.rotx(alpha))
        np.testing.assert_allclose(dh.dh_standard(a, alpha, d, theta), expected, atol=TOL)


def test_dh_modified_is_rx_tx_rz_tz(rng: np.random.Generator) -> None:
    for a, alpha, d, theta in rng.uniform(-3.0, 3.0, size=(50, 4)):
        expected = rot4(rep.rotx(alpha)) @ trans(a, 0, 0) @ rot4(rep.rotz(theta)) @ trans(0, 0, d)
        np.testing.assert_allclose(dh.dh_modified(a, alpha, d, theta), expected, atol=TOL)


def test_dh_modified_is_the_matrix_printed_in_section_5_1(rng: np.random.Generator) -> None:
    """Element by element against the A_i printed in §5.1 of NIST TN 1258."""
    for a_prev, alpha_prev, d_i, theta_i in rng.uniform(-3.0, 3.0, size=(20, 4)):
        ct, st = math.cos(theta_i), math.sin(theta_i)
        ca, sa = math.cos(alpha_prev), math.sin(alpha_prev)
        printed = [
            [ct, -st, 0.0, a_prev],
            [st * ca, ct * ca, -sa, -sa * d_i],
            [st * sa, ct * sa, ca, ca * d_i],
            [0.0, 0.0, 0.0, 1.0],
        ]
        A = dh.dh_modified(a_prev, alpha_prev, d_i, theta_i)
        for r in range(4):
            for c in range(4):
                assert abs(A[r, c] - printed[r][c]) < TOL, (r, c)


def test_dh_out_parameter() -> None:
    buf = np.empty((4, 4))
    assert dh.dh_standard(0.1, 0.2, 0.3, 0.4, out=buf) is buf
    np.testing.assert_array_equal(buf, dh.dh_standard(0.1, 0.2, 0.3, 0.4))
    assert dh.dh_modified(0.1, 0.2, 0.3, 0.4, out=buf) is buf
    np.testing.assert_array_equal(buf, dh.dh_modified(0.1, 0.2, 0.3, 0.4))


# ------------------------------------------------------------------------------------------------
# Chains
# ------------------------------------------------------------------------------------------------


def test_planar_two_link_closed_form(rng: np.random.Generator) -> None:
    l1, l2 = 0.7, 0.4
    rows = [[l1, 0.0, 0.0, 0.0], [l2, 0.0, 0.0, 0.0]]
    for q1, q2 in rng.uniform(-PI, PI, size=(20, 2)):
        T = dh.chain_transform(rows, [q1, q2])
        c1, s1, c12, s12 = math.cos(q1), math.sin(q1), math.cos(q1 + q2), math.sin(q1 + q2)
        expected = np.array(
            [
                [c12, -s12, 0.0, l1 * c1 + l2 * c12],
                [s12, c12, 0.0, l1 * s1 + l2 * s12],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        np.testing.assert_allclose(T, expected, atol=TOL)


def pinocchio_chain(rows: np.ndarray, convention: str, types: list[str]) -> tuple[pin.Model, pin.SE3]:
    """The same chain built from Pinocchio joints (independent composition and joint motion).

    Standard: A_i = J_i(q) · M_i with M_i = dh_standard(row at q = 0): joint i+1 sits at frame i.
    Modified: A_i = P_i · J_i(q) with P_i = dh_modified(row at q = 0): joint i sits at frame i.
    J is Rot(z, q) or Trans(z, q); both commute with Rot(z, ·) Trans(z, ·), which makes these exact.
    """
    model = pin.Model()
    parent = 0
    placement = pin.SE3.Identity()
    for i, (row, kind) in enumerate(zip(rows, types, strict=True)):
        a, alpha, d, theta = row
        if convention == "standard":
            joint_placement, after = placement, pin.SE3(dh.dh_standard(a, alpha, d, theta))
        else:
            joint_placement, after = placement * pin.SE3(dh.dh_modified(a, alpha, d, theta)), pin.SE3.Identity()
        joint = pin.JointModelRZ() if kind == "revolute" else pin.JointModelPZ()
        parent = model.addJoint(parent, joint, joint_placement, f"j{i + 1}")
        placement = after
    return model, placement


@pytest.mark.parametrize(
    ("rows", "convention", "types"),
    [
        (PUMA560, "standard", ["revolute"] * 6),
        (STANFORD, "standard", STANFORD_TYPES),
        (PANDA, "modified", ["revolute"] * 7),
    ],
    ids=["puma560", "stanford", "panda"],
)
def test_chain_against_pinocchio(rows: np.ndarray, convention: str, types: list[str], rng: np.random.Generator) -> None:
    chain = dh.DHChain(rows, convention, types)
    model, tip = pinocchio_chain(rows, convention, types)
    data = model.createData()
    out = np.empty((4, 4))
    for _ in range(20):
        q = rng.uniform(-PI, PI, size=len(rows))
        pin.forwardKinematics(model, data, q)
        expected = (data.oMi[model.njoints - 1] * tip).homogeneous
        np.testing.assert_allclose(chain.transform(q), expected, atol=TOL)
        assert chain.transform(q, out=out) is out
        np.testing.assert_allclose(out, expected, atol=TOL)
        frames = chain.frame_transforms(q)
        np.testing.assert_array_equal(frames[0], np.eye(4))
        np.testing.assert_allclose(frames[-1], expected, atol=TOL)


def test_panda_zero_configuration_flange() -> None:
    """The Franka Panda's flange at q = 0 is 0.088 m forward and 0.926 m up, pointing down."""
    T = dh.chain_transform(PANDA, np.zeros(7), "modified")
    np.testing.assert_allclose(T[:3, 3], [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-4)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-4)  # 1.5708 is π/2 to 4e-6


def test_offsets_and_prismatic_joint_variable() -> None:
    rows = [[0.1, 0.2, 0.3, 0.4], [0.5, -0.6, 0.7, -0.8]]
    q = [0.25, 0.05]
    T = dh.chain_transform(rows, q, "standard", ["R", "p"])
    expected = dh.dh_standard(0.1, 0.2, 0.3, 0.4 + 0.25) @ dh.dh_standard(0.5, -0.6, 0.7 + 0.05, -0.8)
    np.testing.assert_allclose(T, expected, atol=TOL)
    T = dh.chain_transform(rows, q, "modified", ["prismatic", "Revolute"])
    expected = dh.dh_modified(0.1, 0.2, 0.3 + 0.25, 0.4) @ dh.dh_modified(0.5, -0.6, 0.7, -0.8 + 0.05)
    np.testing.assert_allclose(T, expected, atol=TOL)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"dh_rows": np.zeros((3, 3))}, "dh_rows"),
        ({"dh_rows": np.zeros((0, 4))}, "dh_rows"),
        ({"dh_rows": [[0.0, 0.0, math.nan, 0.0]]}, "dh_rows"),
        ({"dh_rows": np.zeros((2, 4)), "convention": "craig"}, "convention"),
        ({"dh_rows": np.zeros((2, 4)), "joint_types": ["revolute"]}, "joint_types"),
        ({"dh_rows": np.zeros((2, 4)), "joint_types": ["revolute", "spherical"]}, "joint_types[1]"),
    ],
)
def test_chain_validation_names_the_key(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as err:
        dh.DHChain(**kwargs)  # type: ignore[arg-type]
    assert err.value.key == key


def test_chain_rejects_wrong_number_of_joint_values() -> None:
    with pytest.raises(ValueError, match="2 joints"):
        dh.DHChain(np.zeros((2, 4))).transform([0.0])


# ------------------------------------------------------------------------------------------------
# Whitney-Lozinski W matrices
# ------------------------------------------------------------------------------------------------


def test_w_matrix_is_the_product_of_section_5_1(rng: np.random.Generator) -> None:
    for theta, y, z, phi, omega, psi in rng.uniform(-3.0, 3.0, size=(50, 6)):
        expected = (
            rot4(rep.roty(theta)) @ trans(0, y, z) @ rot4(rep.rotz(phi)) @ rot4(rep.roty(omega)) @ rot4(rep.rotx(psi))
        )
        np.testing.assert_allclose(dh.w_matrix(theta, y, z, phi, omega, psi), expected, atol=TOL)


def test_w_params_from_transform_round_trip(rng: np.random.Generator) -> None:
    transforms = [
        rep.make_transform(rep.quat_to_matrix(rng.normal(size=4)), rng.uniform(-1, 1, size=3)) for _ in range(100)
    ]
    transforms += [
        np.eye(4),
        rep.make_transform(rep.rotx(0.3), [0.0, 0.5, 0.0]),  # origin on the y axis: θ = 0
        dh.w_matrix(0.2, 0.1, 0.3, 0.4, PI / 2, -0.6),  # Ω at gimbal lock
        dh.w_matrix(-2.0, 0.1, 0.3, 0.4, -PI / 2, 0.9),
    ]
    for T in transforms:
        p = dh.w_params_from_transform(T)
        assert p[2] >= 0.0
        np.testing.assert_allclose(dh.w_matrix(*p), T, atol=TOL)


def test_w_chain_reproduces_a_dh_chain(rng: np.random.Generator) -> None:
    """W links built from the PUMA 560 DH links give the same T_N.

    The W joint axis is y, the DH one z: with C = Rot(x, π/2) (so C e_y = e_z) the W frames are the DH
    frames turned by C, W_i(q) = Cᵀ A_i(q) C = Rot(y, q) Cᵀ A_i(0) C, and W_1 ... W_N = Cᵀ T_N C.
    """
    C = rot4(rep.rotx(PI / 2))
    params = [dh.w_params_from_transform(C.T @ dh.dh_standard(*row) @ C) for row in PUMA560]
    chain = dh.DHChain(PUMA560)
    for _ in range(20):
        q = rng.uniform(-PI, PI, size=6)
        T_w = np.eye(4)
        for qi, (theta0, y, z, phi, omega, psi) in zip(q, params, strict=True):
            T_w = T_w @ dh.w_matrix(qi + theta0, y, z, phi, omega, psi)
        np.testing.assert_allclose(C @ T_w @ C.T, chain.transform(q), atol=TOL)


# ------------------------------------------------------------------------------------------------
# Nearly parallel consecutive axes: DH d ~ 1/ε, W parameters bounded (§4.1.1)
# ------------------------------------------------------------------------------------------------


def standard_dh_between_axes(point: np.ndarray, direction: np.ndarray) -> tuple[float, float, float, float]:
    """Standard DH (a, alpha, d, theta) of the link from frame i-1 = identity (joint axis z through the
    origin) to the joint axis through ``point`` along ``direction``: frame i's z is that axis and its
    origin the foot of the common normal. Requires non-parallel axes."""
    u = direction / np.linalg.norm(direction)
    ez = np.array([0.0, 0.0, 1.0])
    n = np.cross(ez, u)
    x_i = n / np.linalg.norm(n)
    # Closest points t ez and point + s u of the two lines.
    b, d0, e = ez @ u, ez @ -point, u @ -point
    den = n @ n  # = 1 - b², without its cancellation for nearly parallel axes
    t = (b * e - d0) / den
    s = (e - b * d0) / den
    foot_next = point + s * u
    a = float((foot_next - t * ez) @ x_i)
    alpha = math.atan2(float(np.cross(ez, u) @ x_i), float(b))
    theta = math.atan2(float(x_i[1]), float(x_i[0]))
    return a, alpha, float(t), theta


@pytest.mark.parametrize("eps", [1e-2, 1e-4, 1e-6])
def test_nearly_parallel_axes_dh_d_blows_up_w_params_stay_bounded(eps: float) -> None:
    """Joint axis 1 is z_0; joint 2 sits L away at P, its axis tilted by ε towards axis 1 in their common
    plane, so the two axes meet L cot ε away along z_0: the DH frame must go there. The W frame can stay
    at the physical joint, and its parameters are (0, 0, L, 0, 0, -ε): bounded, continuous at ε = 0."""
    L = 0.5  # [m] the physical distance between the two joints
    P = np.array([0.0, -L, 0.0])

    def axis_direction(e: float) -> np.ndarray:
        return np.array([0.0, math.sin(e), math.cos(e)])

    # DH: the common normal slides to the intersection point, d = L cot ε.
    a, alpha, d, theta = standard_dh_between_axes(P, axis_direction(eps))
    A = dh.dh_standard(a, alpha, d, theta)
    np.testing.assert_allclose(A[:3, 2], axis_direction(eps), atol=TOL)  # z_1 is the second axis ...
    assert np.linalg.norm(np.cross(A[:3, 3] - P, axis_direction(eps))) < 1e-12 * abs(d)  # ... through P
    assert abs(a) < 1e-12 * abs(d)
    assert abs(d * eps / L - 1.0) < eps  # d = L cot ε ~ L/ε
    d_twice = standard_dh_between_axes(P, axis_direction(2 * eps))[2]
    assert abs(d - d_twice) > 0.4 * L / eps  # and hypersensitive to the misalignment

    # W model: joint axes along y. W frame 0 is DH frame 0 turned by C (y_0 = axis 1); W frame 1 is put
    # at the physical joint P with y_1 along the second axis.
    C = rot4(rep.rotx(PI / 2))

    def w_params(e: float) -> np.ndarray:
        T_0_1 = rep.make_transform(C[:3, :3] @ rep.rotx(-e), P)  # in DH frame 0; y_1 = axis_direction(e)
        return dh.w_params_from_transform(C.T @ T_0_1)

    p_eps, p_zero = w_params(eps), w_params(0.0)
    np.testing.assert_allclose(p_zero, [0.0, 0.0, L, 0.0, 0.0, 0.0], atol=TOL)
    np.testing.assert_allclose(p_eps, [0.0, 0.0, L, 0.0, 0.0, -eps], atol=TOL)
    assert np.linalg.norm(p_eps - p_zero) <= eps * (1.0 + 1e-9)  # Lipschitz through ε = 0 (parallel axes)
    T_0_1 = C @ dh.w_matrix(*p_eps)
    np.testing.assert_allclose(T_0_1[:3, 3], P, atol=TOL)
    np.testing.assert_allclose(T_0_1[:3, 1], axis_direction(eps), atol=TOL)
