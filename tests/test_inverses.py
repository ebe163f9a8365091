"""Jacobian inverses (§4.1.2, §5.2) against independent references and physical identities."""

from __future__ import annotations

import functools
import math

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
    singularity_robust_lambda,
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


class ReferenceInverseSupport:
    """The straightforward implementation InverseSupport had before calling LAPACK directly:
    w from ``np.linalg.det``, the damped inverse through ``scipy.linalg.cho_factor`` / ``cho_solve``."""

    def __init__(self, w0: float = 0.01, lambda_max: float = 0.02) -> None:
        self.w0, self.lambda_max = w0, lambda_max

    def update(self, J: np.ndarray) -> None:
        JJt = J @ J.T
        det = np.linalg.det(JJt)
        self.w = math.sqrt(det) if det > 0.0 else 0.0
        self.lam = singularity_robust_lambda(self.w, self.w0, self.lambda_max)
        self.J_inv = damped_inverse(J, self.lam)
        self.N = np.eye(J.shape[1]) - self.J_inv @ J


def assert_same_inverse(s: InverseSupport, ref: ReferenceInverseSupport, J: np.ndarray, tol: float = 1e-12) -> None:
    """The same w and λ as the reference to rounding, and for that λ the same damped inverse and projector.

    w = √det(J Jᵀ), by det or by Cholesky alike, carries a rounding error of ~ε κ(J Jᵀ) relative, which
    near a singularity exceeds 1e-12 (κ up to 1e9 on random states): there the bound is 4 ε κ
    (measured on 2000 random states of each robot: ≤ 0.3 ε κ); λ follows w with |dλ/dw| ≤ 2 λ_max / w0.
    """
    kappa = float(np.linalg.cond(J @ J.T))
    tol_w = max(tol, 4 * np.finfo(float).eps * kappa)
    assert s.w == pytest.approx(ref.w, rel=tol_w, abs=1e-15)
    assert s.lam == pytest.approx(ref.lam, abs=2 * ref.lambda_max / ref.w0 * tol_w * ref.w + 1e-15)
    J_inv = ref.J_inv if s.lam == ref.lam else damped_inverse(J, s.lam)
    N = np.eye(J.shape[1]) - J_inv @ J
    scale = np.abs(J_inv).max()
    np.testing.assert_allclose(s.J_inv, J_inv, rtol=0, atol=tol * max(1.0, scale))
    np.testing.assert_allclose(s.N, N, rtol=0, atol=tol * max(1.0, scale * np.abs(J).max()))


@pytest.mark.parametrize("name", ["puma560", "panda", "stanford"])
def test_inverse_support_matches_the_reference_on_random_states(name: str) -> None:
    robot = nasrem.load_robot(name)
    k = CzKinematics(robot, CoordinateSystem.for_robot(robot, "world"))
    s, ref = InverseSupport(6, robot.dof), ReferenceInverseSupport()
    rng = np.random.default_rng(7)
    damped = 0
    for _ in range(200):
        k.update(rng.uniform(robot.lower * 0.95, robot.upper * 0.95), np.zeros(robot.dof))
        s.update(k.J)
        ref.update(k.J)
        assert_same_inverse(s, ref, k.J)
        damped += s.lam > 0.0
    assert damped < 200  # most random states are away from singularities (λ = 0, the exact J⁺)


def test_inverse_support_matches_the_reference_approaching_the_puma_wrist_singularity() -> None:
    """q5 → 0 down to 1e-3 rad (w = 9e-5, λ ≈ λ_max): the same w, λ, J_inv and N to rounding."""
    s, ref = InverseSupport(6, 6), ReferenceInverseSupport()
    lambdas = []
    for q5 in np.concatenate([np.geomspace(0.3, 1e-3, 40), -np.geomspace(0.3, 1e-3, 40)]):
        q = PUMA_Q.copy()
        q[4] = q5
        J = puma_wrist_centre_jacobian(q)
        s.update(J)
        ref.update(J)
        assert_same_inverse(s, ref, J)
        lambdas.append(s.lam)
    assert lambdas[0] == 0.0 and max(lambdas) > 0.9 * 0.02  # undamped far away, fully damped near


def test_inverse_support_at_the_singularity_agrees_with_the_svd_and_damps_like_the_reference() -> None:
    """At q5 ≤ 1e-4 rad, w from J Jᵀ (by det or by Cholesky alike) carries rounding noise of ~√ε: w is
    checked against the product of J's singular values instead, and J_inv, N against the damped
    inverse with the same λ; a J that lost rank exactly gets w = 0 and λ = λ_max."""
    s = InverseSupport(6, 6)
    for q5 in [1e-4, 1e-6, 1e-8, 1e-10, 0.0]:
        q = PUMA_Q.copy()
        q[4] = q5
        J = puma_wrist_centre_jacobian(q)
        s.update(J)
        w_svd = float(np.prod(np.linalg.svd(J, compute_uv=False)))
        assert s.w == pytest.approx(w_svd, abs=1e-8)
        assert s.lam == pytest.approx(singularity_robust_lambda(w_svd, 0.01, 0.02), abs=4e-8)
        J_inv = damped_inverse(J, s.lam)
        np.testing.assert_allclose(s.J_inv, J_inv, rtol=0, atol=1e-12 * np.abs(J_inv).max())
        np.testing.assert_allclose(s.N, np.eye(6) - J_inv @ J, rtol=0, atol=1e-12)
    J = puma_wrist_centre_jacobian(PUMA_Q)
    J[5] = 0.0  # no ω_z at all: rank 5, and J Jᵀ singular in floating point too
    s.update(J)
    assert s.w == 0.0 and s.lam == 0.02
    np.testing.assert_allclose(s.J_inv, damped_inverse(J, 0.02), rtol=0, atol=1e-12)


def test_inverse_support_on_the_rows_of_a_task_and_on_a_redundant_arm() -> None:
    """Fewer task rows than 6 (teleoperation with free directions) and 7 joints: same as the reference."""
    panda = nasrem.load_robot("panda")
    rng = np.random.default_rng(8)
    s3, s6, ref = InverseSupport(3, 7), InverseSupport(6, 7), ReferenceInverseSupport()
    for _ in range(50):
        J = panda.jacobian(rng.uniform(panda.lower, panda.upper))
        s6.update(J)
        ref.update(J)
        assert_same_inverse(s6, ref, J)
        s3.update(J[:3])
        ref.update(J[:3])
        assert_same_inverse(s3, ref, J[:3])


def test_inverse_support_without_damping_refuses_a_singular_jacobian() -> None:
    s = InverseSupport(6, 6, lambda_max=0.0)
    J = puma_wrist_centre_jacobian(PUMA_Q)
    J[5] = 0.0
    with pytest.raises(SingularConfiguration, match="not positive definite"):
        s.update(J)


def test_damped_inverse_matches_the_textbook_formula_and_refuses_a_rank_loss_without_damping() -> None:
    panda = nasrem.load_robot("panda")
    rng = np.random.default_rng(9)
    for lam in (0.0, 1e-4, 0.02, 1.0):
        J = panda.jacobian(rng.uniform(panda.lower, panda.upper))
        expected = J.T @ np.linalg.inv(J @ J.T + lam * np.eye(6))
        np.testing.assert_allclose(damped_inverse(J, lam), expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    J = puma_wrist_centre_jacobian(PUMA_Q)
    J[5] = 0.0
    with pytest.raises(SingularConfiguration):
        damped_inverse(J, 0.0)
    with pytest.raises(SingularConfiguration):
        pseudoinverse(J)
    assert np.all(np.isfinite(damped_inverse(J, 0.01)))
