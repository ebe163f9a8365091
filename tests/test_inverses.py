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


def test_damped_inverse_is_the_svd_pseudoinverse_at_zero_damping() -> None:
    panda = nasrem.load_robot("panda")
    J = panda.jacobian(np.array([0.1, -0.4, 0.2, -1.8, 0.3, 1.5, 0.4]))
    np.testing.assert_allclose(damped_inverse(J, 0.0), np.linalg.pinv(J), rtol=0, atol=1e-12)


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


def test_inverse_support_away_from_singularities_is_numpys_pseudoinverse_and_projector() -> None:
    """λ = 0: J_inv = np.linalg.pinv(J), w = ∏σ_i = √det(J Jᵀ), N = I - J⁺ J the orthogonal projector
    onto J's null space (J N = 0, N² = N = Nᵀ), to 1e-10."""
    panda = nasrem.load_robot("panda")
    J = panda.jacobian(np.array([0.1, -0.4, 0.2, -1.8, 0.3, 1.5, 0.4]))
    s = InverseSupport(6, 7)
    s.update(J)
    assert s.lam == 0.0
    sigma = np.linalg.svd(J, compute_uv=False)
    assert s.w == pytest.approx(np.prod(sigma), rel=1e-10)
    assert manipulability(J) == pytest.approx(np.prod(sigma), rel=1e-10)
    np.testing.assert_allclose(s.J_inv, np.linalg.pinv(J), atol=1e-10)
    np.testing.assert_allclose(J @ s.J_inv, np.eye(6), atol=1e-10)
    for N in (s.N, nullspace_projector(J)):
        np.testing.assert_allclose(J @ N, 0.0, atol=1e-10)
        np.testing.assert_allclose(N @ N, N, atol=1e-10)
        np.testing.assert_allclose(N, N.T, atol=1e-10)
        assert np.trace(N) == pytest.approx(1.0, abs=1e-10)  # rank 7 - 6


def svd_damped_inverse(J: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """(J_λ, N_λ) from J's singular value decomposition J = U Σ Vᵀ, independent of any Cholesky:
    J_λ = Jᵀ (J Jᵀ + λ I)⁻¹ = V diag(σ / (σ² + λ)) Uᵀ and N_λ = I - J_λ J = V diag(λ / (σ² + λ), 1…) Vᵀ
    (the damping λ is in the units of J Jᵀ, as in :func:`damped_inverse`)."""
    U, sigma, Vt = np.linalg.svd(J)
    k, n = J.shape
    J_inv = Vt[:k].T @ np.diag(sigma / (sigma**2 + lam)) @ U.T
    kept = np.ones(n)
    kept[:k] = lam / (sigma**2 + lam)
    return J_inv, Vt.T @ np.diag(kept) @ Vt


def nakamura_lambda(w: float, w0: float, lambda_max: float) -> float:
    """Nakamura & Hanafusa (1986): λ = λ_max (1 - w/w0)² below w0, 0 above (written out here)."""
    return lambda_max * (1.0 - w / w0) ** 2 if w < w0 else 0.0


def assert_support_is_the_svd_reference(
    s: InverseSupport, J: np.ndarray, w0: float = 0.01, lambda_max: float = 0.02
) -> None:
    """w = ∏σ_i, λ = Nakamura's λ(w), J_inv and N = the SVD formulas at the support's λ, each to the rounding
    of the support's Cholesky route:

    - w: ∏ L_ii of J Jᵀ = L Lᵀ carries a relative error ~ ε κ(J Jᵀ), the product of J's singular values
      one of ~ k ε κ(J): the bound is max(1e-12, 4 ε κ(J)²) relative (measured on 2000 random states of
      each robot: ≤ 1.1 ε κ(J)², the Stanford arm; ≤ 0.22 ε κ(J)² the others);
    - λ follows w with |dλ/dw| ≤ 2 λ_max / w0;
    - J_inv: a Cholesky solve of J Jᵀ + λI, error ~ ε κ(J Jᵀ + λI) of its largest entry: bound
      max(1e-12, 16 ε κ) (measured ≤ 6.1 ε κ, the Stanford arm; ≤ 0.7 ε κ the others); N the same
      times |J| (measured ≤ 0.35 ε κ |J_inv| |J|).
    """
    sigma = np.linalg.svd(J, compute_uv=False)
    eps = np.finfo(float).eps
    w_svd = float(np.prod(sigma))
    tol_w = max(1e-12, 4 * eps * (sigma[0] / sigma[-1]) ** 2)
    assert s.w == pytest.approx(w_svd, rel=tol_w, abs=1e-15)
    tol_lam = 2 * lambda_max / w0 * tol_w * w_svd + 1e-15
    assert s.lam == pytest.approx(nakamura_lambda(w_svd, w0, lambda_max), abs=tol_lam)
    J_inv, N = svd_damped_inverse(J, s.lam)
    kappa = (sigma[0] ** 2 + s.lam) / (sigma[-1] ** 2 + s.lam)
    tol = max(1e-12, 16 * eps * kappa)
    scale = max(1.0, np.abs(J_inv).max())
    np.testing.assert_allclose(s.J_inv, J_inv, rtol=0, atol=tol * scale)
    np.testing.assert_allclose(s.N, N, rtol=0, atol=tol * scale * max(1.0, np.abs(J).max()))
    if s.lam == 0.0:  # exactly J⁺ (J⁻¹ when square): a right inverse and an orthogonal projector
        np.testing.assert_allclose(J @ s.J_inv, np.eye(J.shape[0]), rtol=0, atol=tol * scale * np.abs(J).max())
        np.testing.assert_allclose(J @ s.N, 0.0, atol=tol * scale * np.abs(J).max() ** 2)


@pytest.mark.parametrize("name", ["puma560", "panda", "stanford"])
def test_inverse_support_is_the_svd_reference_on_random_states(name: str) -> None:
    robot = nasrem.load_robot(name)
    k = CzKinematics(robot, CoordinateSystem.for_robot(robot, "world"))
    s = InverseSupport(6, robot.dof)
    rng = np.random.default_rng(7)
    damped = 0
    for _ in range(200):
        k.update(rng.uniform(robot.lower * 0.95, robot.upper * 0.95), np.zeros(robot.dof))
        s.update(k.J)
        assert_support_is_the_svd_reference(s, k.J)
        damped += s.lam > 0.0
    assert damped < 200  # most random states are away from singularities (λ = 0, the exact J⁺)


def test_inverse_support_approaching_the_puma_wrist_singularity_is_the_svd_reference() -> None:
    """q5 → 0 down to 1e-3 rad (w = 9e-5, λ ≈ λ_max): w, λ, J_inv and N as the SVD says."""
    s = InverseSupport(6, 6)
    lambdas = []
    for q5 in np.concatenate([np.geomspace(0.3, 1e-3, 40), -np.geomspace(0.3, 1e-3, 40)]):
        q = PUMA_Q.copy()
        q[4] = q5
        J = puma_wrist_centre_jacobian(q)
        s.update(J)
        assert_support_is_the_svd_reference(s, J)
        lambdas.append(s.lam)
    assert lambdas[0] == 0.0 and max(lambdas) > 0.9 * 0.02  # undamped far away, fully damped near


def test_inverse_support_at_the_singularity_agrees_with_the_svd() -> None:
    """At q5 ≤ 1e-4 rad, w from J Jᵀ (by det or by Cholesky alike) carries rounding noise of ~√ε: w is
    checked to 1e-8 absolute against the product of J's singular values, λ against Nakamura's λ of that
    w, and J_inv, N against the SVD formulas with the support's λ (to 1e-12 of J_inv's scale); a J that
    lost rank exactly gets w = 0 and λ = λ_max."""
    s = InverseSupport(6, 6)
    for q5 in [1e-4, 1e-6, 1e-8, 1e-10, 0.0]:
        q = PUMA_Q.copy()
        q[4] = q5
        J = puma_wrist_centre_jacobian(q)
        s.update(J)
        w_svd = float(np.prod(np.linalg.svd(J, compute_uv=False)))
        assert s.w == pytest.approx(w_svd, abs=1e-8)
        assert s.lam == pytest.approx(nakamura_lambda(w_svd, 0.01, 0.02), abs=4e-8)
        J_inv, N = svd_damped_inverse(J, s.lam)
        np.testing.assert_allclose(s.J_inv, J_inv, rtol=0, atol=1e-12 * np.abs(J_inv).max())
        np.testing.assert_allclose(s.N, N, rtol=0, atol=1e-12 * max(1.0, np.abs(J_inv).max()))
    J = puma_wrist_centre_jacobian(PUMA_Q)
    J[5] = 0.0  # no ω_z at all: rank 5, and J Jᵀ singular in floating point too
    s.update(J)
    assert s.w == 0.0 and s.lam == 0.02
    J_inv, N = svd_damped_inverse(J, 0.02)
    np.testing.assert_allclose(s.J_inv, J_inv, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.N, N, rtol=0, atol=1e-12)
    assert np.linalg.norm(J_inv @ np.array([0, 0, 0, 0, 0, 1.0])) == 0.0  # the lost direction asks nothing


def test_the_damped_inverse_is_the_damped_least_squares_solution() -> None:
    """θ̇ = J_λ ẋ minimises |J θ̇ - ẋ|² + λ |θ̇|²: the same as numpy's least squares of the stacked
    system [J; √λ I] θ̇ = [ẋ; 0], with its normal equation Jᵀ (J θ̇ - ẋ) + λ θ̇ = 0 (to 1e-10); and
    J N_λ = λ (J Jᵀ + λI)⁻¹ J (np.linalg.solve): the damped projector lets the task move a little."""
    rng = np.random.default_rng(3)
    s = InverseSupport(6, 6)
    for q5 in [0.3, 0.05, 1e-3, 0.0]:
        q = PUMA_Q.copy()
        q[4] = q5
        J = puma_wrist_centre_jacobian(q)
        s.update(J)
        lam = s.lam
        xd = rng.normal(size=6)
        qd = s.J_inv @ xd
        A = np.vstack([J, np.sqrt(lam) * np.eye(6)])
        qd_lstsq = np.linalg.lstsq(A, np.concatenate([xd, np.zeros(6)]), rcond=None)[0]
        if lam > 0.0:
            np.testing.assert_allclose(qd, qd_lstsq, rtol=0, atol=1e-10 * max(1.0, np.abs(qd).max()))
            np.testing.assert_allclose(J.T @ (J @ qd - xd) + lam * qd, 0.0, atol=1e-10)
            JN = lam * np.linalg.solve(J @ J.T + lam * np.eye(6), J)
            np.testing.assert_allclose(J @ s.N, JN, rtol=0, atol=1e-10)
            np.testing.assert_allclose(s.N, s.N.T, atol=1e-10)
        else:
            np.testing.assert_allclose(J @ qd, xd, atol=1e-10)
            np.testing.assert_allclose(qd, qd_lstsq, atol=1e-10)
    assert lam > 0.99 * 0.02  # at q5 = 0 (w is rounding noise): fully damped


@pytest.mark.parametrize("rows", [3, 6])
def test_inverse_support_on_the_rows_of_a_task_and_on_a_redundant_arm(rows: int) -> None:
    """Fewer task rows than 6 (teleoperation with free directions) and 7 joints: the SVD reference; the
    pseudoinverse gives the shortest joint rates that meet the task."""
    panda = nasrem.load_robot("panda")
    rng = np.random.default_rng(8)
    s = InverseSupport(rows, 7)
    for _ in range(50):
        J = panda.jacobian(rng.uniform(panda.lower, panda.upper))[:rows]
        s.update(J)
        assert_support_is_the_svd_reference(s, J)
        if s.lam == 0.0:
            xd = rng.normal(size=rows)
            qd0 = s.J_inv @ xd
            qd1 = qd0 + s.N @ rng.normal(size=7)
            np.testing.assert_allclose(J @ qd1, xd, atol=1e-9)
            assert np.linalg.norm(qd1) >= np.linalg.norm(qd0) - 1e-12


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
        expected = np.linalg.solve(J @ J.T + lam * np.eye(6), J).T  # Jᵀ (J Jᵀ + λI)⁻¹, J Jᵀ symmetric
        np.testing.assert_allclose(damped_inverse(J, lam), expected, rtol=0, atol=1e-9 * np.abs(expected).max())
        np.testing.assert_allclose(damped_inverse(J, lam), svd_damped_inverse(J, lam)[0], rtol=0, atol=1e-9)
    J = puma_wrist_centre_jacobian(PUMA_Q)
    J[5] = 0.0
    with pytest.raises(SingularConfiguration):
        damped_inverse(J, 0.0)
    with pytest.raises(SingularConfiguration):
        pseudoinverse(J)
    assert np.all(np.isfinite(damped_inverse(J, 0.01)))


def test_the_inverse_computes_into_given_arrays_as_into_its_own() -> None:
    """The kinematics support's J_inv and N straight into its record's (aligned) fields: the same numbers
    as into its own arrays, in those arrays, and wrong shapes refused."""
    from nasrem.interfaces.records import record_dtypes

    rng = np.random.default_rng(3)
    J = rng.normal(size=(6, 7))
    value = np.zeros((), dtype=record_dtypes(7)["wm.kinematics"])
    into = InverseSupport(6, 7, out_J_inv=value["J_inv"], out_N=value["N"])
    own = InverseSupport(6, 7)
    into.update(J)
    own.update(J)
    np.testing.assert_array_equal(value["J_inv"], own.J_inv)
    np.testing.assert_array_equal(value["N"], own.N)
    assert np.shares_memory(into.J_inv, value) and np.shares_memory(into.N, value)
    with pytest.raises(ValueError, match="out_J_inv"):
        InverseSupport(6, 7, out_J_inv=np.zeros((6, 7)))
