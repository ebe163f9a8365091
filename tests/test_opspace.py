"""Operational-space terms (NIST TN 1258 §4.1.2, Khatib 1987): identities, dynamics and singularities."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import nasrem
from nasrem.errors import SingularConfiguration
from nasrem.wm.opspace import OperationalSpaceSupport, damped_spd_inverse, operational_space_terms

PUMA_A3, PUMA_D4 = 0.0203, 0.4318
ELBOW_SINGULAR_Q3 = -math.atan2(PUMA_D4, PUMA_A3)  # forearm in line with the upper arm


@pytest.fixture(scope="module")
def puma():
    return nasrem.load_robot("puma560")


@pytest.fixture(scope="module")
def panda():
    return nasrem.load_robot("panda")


def _regular_states(robot, ops, count, seed=0):
    """Random states where J A⁻¹ Jᵀ is well away from singular (σ_min > 10 ε)."""
    rng = np.random.default_rng(seed)
    found = 0
    while found < count:
        q = rng.uniform(robot.lower, robot.upper)
        qd = rng.uniform(-1.5, 1.5, robot.dof)
        ops.update(q, qd)
        if ops.sigma_min > 10 * ops.singular_threshold:
            found += 1
            yield q, qd


@pytest.mark.parametrize("name", ["puma560", "panda"])
@pytest.mark.parametrize("reference", ["world", "end_effector"])
@pytest.mark.parametrize("rows", [None, (0, 1, 2)])
def test_identities_away_from_singularities(name, reference, rows):
    """Λ J A⁻¹ Jᵀ = I, J J̄ = I, J̄ᵀ Nᵀ = 0, J N = 0, N² = N (tolerance 1e-9)."""
    robot = nasrem.load_robot(name)
    ops = OperationalSpaceSupport(robot, reference=reference, rows=rows)
    k = ops.k
    for _q, _qd in _regular_states(robot, ops, 4):
        S = ops.J @ ops.A_inv @ ops.J.T
        scale = max(1.0, np.abs(ops.Lambda).max())
        assert np.abs(ops.Lambda @ S - np.eye(k)).max() < 1e-9 * scale
        assert np.abs(ops.J @ ops.J_bar - np.eye(k)).max() < 1e-9
        assert np.abs(ops.J_bar.T @ ops.N_T).max() < 1e-9
        assert np.abs(ops.J @ ops.N).max() < 1e-9
        assert np.abs(ops.N @ ops.N - ops.N).max() < 1e-9
        assert np.allclose(ops.Lambda, ops.Lambda.T, atol=1e-9 * scale)


@pytest.mark.parametrize("reference", ["world", "end_effector"])
def test_jdot_qd_matches_finite_differences(panda, reference):
    """J̇ θ̇ (frame acceleration at θ̈ = 0) = d/dt J(θ + t θ̇) θ̇ by central differences (1e-6)."""
    ops = OperationalSpaceSupport(panda, reference=reference)
    pin_ref = pin.LOCAL_WORLD_ALIGNED if reference == "world" else pin.LOCAL
    data = panda.model.createData()
    h = 1e-6
    for q, qd in _regular_states(panda, ops, 3, seed=1):
        Jp = pin.computeFrameJacobian(panda.model, data, q + h * qd, panda.tool_id, pin_ref)
        Jm = pin.computeFrameJacobian(panda.model, data, q - h * qd, panda.tool_id, pin_ref)
        assert np.allclose(ops.Jdot_qd, (Jp - Jm) / (2 * h) @ qd, atol=1e-6)


@pytest.mark.parametrize("name", ["puma560", "panda"])
@pytest.mark.parametrize("reference", ["world", "end_effector"])
def test_operational_space_dynamics(name, reference):
    """τ = Jᵀ (Λ a + μ + p) gives the task acceleration ẍ = J θ̈ + J̇ θ̇ = a (θ̈ from Pinocchio ABA)."""
    robot = nasrem.load_robot(name)
    ops = OperationalSpaceSupport(robot, reference=reference)
    data = robot.model.createData()
    rng = np.random.default_rng(2)
    for q, qd in _regular_states(robot, ops, 3, seed=2):
        a = rng.normal(size=6)
        tau = ops.J.T @ (ops.Lambda @ a + ops.mu + ops.p)
        qdd = pin.aba(robot.model, data, q, qd, tau)
        xdd = ops.J @ qdd + ops.Jdot_qd
        assert np.allclose(xdd, a, atol=1e-7 * max(1.0, np.abs(ops.Lambda).max()))
        assert np.allclose(ops.task_acceleration(tau), xdd, atol=1e-8)


def test_null_space_torque_leaves_task_acceleration_unchanged(panda):
    """Panda (7 DOF, 6-D task): adding Nᵀ τ0 changes θ̈ but not ẍ; the task force J̄ᵀ Nᵀ τ0 is 0."""
    ops = OperationalSpaceSupport(panda)
    data = panda.model.createData()
    rng = np.random.default_rng(3)
    for q, qd in _regular_states(panda, ops, 4, seed=3):
        tau = ops.J.T @ (ops.Lambda @ rng.normal(size=6) + ops.mu + ops.p)
        tau0 = rng.normal(scale=20.0, size=7)
        qdd1 = pin.aba(panda.model, data, q, qd, tau)
        qdd2 = pin.aba(panda.model, data, q, qd, tau + ops.N_T @ tau0)
        assert np.abs(qdd2 - qdd1).max() > 1e-2  # the posture torque does something
        assert np.allclose(ops.J @ qdd2, ops.J @ qdd1, atol=1e-8)
        assert np.allclose(ops.J_bar.T @ (ops.N_T @ tau0), 0.0, atol=1e-8)


def test_free_function_matches_support(panda):
    ops = OperationalSpaceSupport(panda, rows=(0, 1, 2))
    for _q, _qd in _regular_states(panda, ops, 2, seed=4):
        t = operational_space_terms(ops.A_inv, ops.J, ops.Jdot_qd, ops.b, ops.g)
        for got, want in ((t.Lambda, ops.Lambda), (t.mu, ops.mu), (t.p, ops.p), (t.J_bar, ops.J_bar), (t.N, ops.N)):
            assert np.allclose(got, want, rtol=1e-12, atol=1e-12)


def test_dynamically_consistent_inverse_minimises_kinetic_energy(panda):
    """J̄ ẋ is the joint rate of least kinetic energy among all θ̇ with J θ̇ = ẋ (Khatib 1987)."""
    ops = OperationalSpaceSupport(panda)
    rng = np.random.default_rng(5)
    for q, _ in _regular_states(panda, ops, 2, seed=5):
        A = panda.inertia(q)
        xd = rng.normal(size=6)
        qd0 = ops.J_bar @ xd
        for _ in range(5):
            other = qd0 + ops.N @ rng.normal(size=7)
            assert np.allclose(ops.J @ other, xd, atol=1e-9)
            assert other @ A @ other >= qd0 @ A @ qd0 - 1e-12


@pytest.mark.parametrize(
    ("joint", "singular_value", "label"),
    [(4, 0.0, "wrist q5 -> 0"), (2, ELBOW_SINGULAR_Q3, "elbow stretched")],
)
def test_lambda_stays_bounded_through_singularities(puma, joint, singular_value, label):
    """Approaching the PUMA's wrist and elbow singularities the damped Λ stays ≤ 1/ε (ε = 1e-3), and
    equals the exact Λ while σ_min ≥ ε; the undamped Λ grows past 1e6 and is refused at the singularity."""
    damped = OperationalSpaceSupport(puma)
    exact = OperationalSpaceSupport(puma, singular_threshold=0.0)
    q = np.array([0.3, -0.6, 0.3, 0.5, 0.7, 0.2])
    bound = 1.0 / damped.singular_threshold
    exact_norms = []
    for delta in (0.3, 1e-1, 3e-2, 1e-2, 1e-3, 1e-4, 1e-5, 0.0):
        q[joint] = singular_value + delta
        damped.update(q, np.zeros(6))
        assert np.linalg.norm(damped.Lambda, 2) <= bound * (1 + 1e-9), label
        assert np.all(np.isfinite(damped.J_bar)) and np.all(np.isfinite(damped.mu))
        if delta > 0:
            exact.update(q, np.zeros(6))
            exact_norms.append(np.linalg.norm(exact.Lambda, 2))
            if damped.sigma_min >= damped.singular_threshold:
                assert np.allclose(damped.Lambda, exact.Lambda, rtol=1e-9, atol=1e-9)
        else:
            with pytest.raises(SingularConfiguration, match="singular"):
                exact.update(q, np.zeros(6))
    assert exact_norms[-1] > 1e6 > bound
    assert exact_norms[-1] > 1e3 * exact_norms[0]


def test_damped_inverse_is_continuous_and_bounded():
    eps = 1e-2
    for s in (1.0, eps * 1.000001, eps, eps * 0.999999, 1e-4, 0.0):
        S = np.diag([2.0, s])
        L, smin = damped_spd_inverse(S, eps)
        assert smin == pytest.approx(s)
        assert L[1, 1] <= 1 / eps + 1e-9
        assert L[1, 1] == pytest.approx(1 / s if s >= eps else s / eps**2)
    with pytest.raises(SingularConfiguration, match="smallest eigenvalue"):
        damped_spd_inverse(np.diag([1.0, 0.0]), 0.0)


def test_bad_arguments_name_what_is_wrong(panda):
    with pytest.raises(ValueError, match=r"no frame 'hand'; frames are link1, .*flange, tool"):
        OperationalSpaceSupport(panda, frame="hand")
    with pytest.raises(ValueError, match="reference must be one of world, end_effector"):
        OperationalSpaceSupport(panda, reference="base")
    with pytest.raises(ValueError, match=r"rows must be distinct indices in 0\.\.5"):
        OperationalSpaceSupport(panda, rows=(0, 7))
    with pytest.raises(ValueError, match="rows must be distinct"):
        OperationalSpaceSupport(panda, rows=(1, 1))
    with pytest.raises(ValueError, match="A_inv must be"):
        operational_space_terms(np.eye(6), np.zeros((3, 7)), np.zeros(3), np.zeros(7), np.zeros(7))
