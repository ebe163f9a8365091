"""Jacobian inverses (§4.1.2, §5.2) against independent references and physical identities."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import nasrem
from nasrem.errors import SingularConfiguration
from nasrem.wm.inverses import (
    InverseSupport,
    block_triangular_inverse,
    damped_inverse,
    exact_inverse,
    manipulability,
    nullspace_projector,
    pseudoinverse,
)
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics

PUMA_Q = np.array([0.4, -0.6, 0.3, 0.7, 0.9, -0.2])


@functools.cache
def puma_kinematics() -> CzKinematics:
    robot = nasrem.load_robot("puma560")
    return CzKinematics(robot, CoordinateSystem.for_robot(robot, "world"))


def puma_wrist_centre_jacobian(q: np.ndarray) -> np.ndarray:
    """The PUMA's flange is its wrist centre (a4 = a5 = a6 = d5 = d6 = 0), so J = [J11 0; J21 J22]."""
    k = puma_kinematics()
    k.update(q, np.zeros(6))
    return k.J.copy()


def test_puma_jacobian_at_the_wrist_centre_is_block_triangular() -> None:
    J = puma_wrist_centre_jacobian(PUMA_Q)
    np.testing.assert_allclose(J[:3, 3:], 0.0, atol=1e-12)


def test_block_triangular_inverse_equals_the_general_inverse_on_the_puma() -> None:
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = PUMA_Q + rng.normal(scale=0.3, size=6)
        J = puma_wrist_centre_jacobian(q)
        np.testing.assert_allclose(block_triangular_inverse(J), np.linalg.inv(J), rtol=1e-9, atol=1e-9)


def test_block_triangular_inverse_refuses_a_non_spherical_wrist_and_singular_blocks() -> None:
    panda = nasrem.load_robot("panda")
    with pytest.raises(ValueError, match="upper-right"):
        block_triangular_inverse(panda.jacobian(np.full(7, 0.3))[:, :6])
    q = PUMA_Q.copy()
    q[4] = 0.0  # wrist singularity: joint 4 and 6 axes align
    with pytest.raises(SingularConfiguration, match="wrist"):
        block_triangular_inverse(puma_wrist_centre_jacobian(q))


def test_exact_inverse_raises_at_a_singularity() -> None:
    q = PUMA_Q.copy()
    q[4] = 0.0
    with pytest.raises(SingularConfiguration):
        exact_inverse(puma_wrist_centre_jacobian(q))


def test_pseudoinverse_via_cholesky_matches_svd_and_gives_minimum_norm() -> None:
    panda = nasrem.load_robot("panda")
    rng = np.random.default_rng(1)
    q = rng.uniform(-1, 1, 7)
    q[3] = -1.5
    J = panda.jacobian(q)
    Jp = pseudoinverse(J)
    np.testing.assert_allclose(Jp, np.linalg.pinv(J), atol=1e-10)
    np.testing.assert_allclose(J @ Jp, np.eye(6), atol=1e-10)
    xd = rng.normal(size=6)
    qd0 = Jp @ xd
    N = nullspace_projector(J, Jp)
    for _ in range(20):  # every other solution J qd = xd is longer
        qd1 = qd0 + N @ rng.normal(size=7)
        np.testing.assert_allclose(J @ qd1, xd, atol=1e-9)
        assert np.linalg.norm(qd1) >= np.linalg.norm(qd0) - 1e-12


def test_nullspace_projector_is_idempotent_symmetric_and_leaves_the_tool_still() -> None:
    panda = nasrem.load_robot("panda")
    q = np.array([0.1, -0.4, 0.2, -1.8, 0.3, 1.5, 0.4])
    J = panda.jacobian(q)
    N = nullspace_projector(J)
    np.testing.assert_allclose(N @ N, N, atol=1e-10)
    np.testing.assert_allclose(N, N.T, atol=1e-10)
    np.testing.assert_allclose(J @ N, 0.0, atol=1e-10)
    assert np.linalg.matrix_rank(N, tol=1e-8) == 1


def test_damped_inverse_is_the_pseudoinverse_at_zero_damping() -> None:
    panda = nasrem.load_robot("panda")
    J = panda.jacobian(np.array([0.1, -0.4, 0.2, -1.8, 0.3, 1.5, 0.4]))
    np.testing.assert_allclose(damped_inverse(J, 0.0), pseudoinverse(J), atol=1e-12)


def test_joint_rates_stay_bounded_through_the_puma_wrist_singularity() -> None:
    """A constant tool twist commanded while q5 sweeps through 0: J⁻¹ blows up, the SR inverse does not."""
    support = InverseSupport(6, 6, w0=0.01, lambda_max=0.02)  # w = 0.071 at q5 = 0.9, 0.018 at q5 = 0.2
    xd = np.array([0.0, 0.0, 0.0, 0.2, 0.1, 0.0])  # [m/s, rad/s]
    exact_peak, robust_peak, lambdas = 0.0, 0.0, []
    for q5 in np.linspace(-0.2, 0.2, 401):
        q = PUMA_Q.copy()
        q[4] = q5
        J = puma_wrist_centre_jacobian(q)
        support.update(J)
        lambdas.append(support.lam)
        robust_peak = max(robust_peak, np.abs(support.J_inv @ xd).max())
        if abs(q5) > 1e-9:
            exact_peak = max(exact_peak, np.abs(np.linalg.solve(J, xd)).max())
    assert exact_peak > 100.0  # rad/s: the exact inverse is unusable near q5 = 0
    assert robust_peak < 5.0  # rad/s, bounded by |xd| / (2 √λ_max) per singular direction
    assert max(lambdas) > 0 and lambdas[0] == 0.0 and lambdas[-1] == 0.0  # damping only near the singularity


def test_inverse_support_matches_the_free_functions_away_from_singularities() -> None:
    panda = nasrem.load_robot("panda")
    J = panda.jacobian(np.array([0.1, -0.4, 0.2, -1.8, 0.3, 1.5, 0.4]))
    s = InverseSupport(6, 7)
    s.update(J)
    assert s.lam == 0.0
    assert s.w == pytest.approx(manipulability(J), rel=1e-10)
    np.testing.assert_allclose(s.J_inv, pseudoinverse(J), atol=1e-10)
    np.testing.assert_allclose(s.N, nullspace_projector(J), atol=1e-10)
