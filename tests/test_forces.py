"""Tests of nasrem.wm.forces: the wrench transform in its three forms (explicit, the note's Jacobian-transpose
form, Pinocchio), τ = Jᵀ F by virtual work, and the strain-gauge wrist model F = R_w W.

Tolerance: TOL = 1e-12 on wrench components of order 1 N / 1 N m.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from nasrem.errors import ConfigError
from nasrem.wm import forces
from nasrem.wm import representations as rep
from nasrem.wm.dh import DHChain

TOL = 1e-12


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1258)


def random_transform(rng: np.random.Generator) -> np.ndarray:
    return rep.make_transform(rep.quat_to_matrix(rng.normal(size=4)), rng.uniform(-1.0, 1.0, size=3))


# ------------------------------------------------------------------------------------------------
# Wrench transforms
# ------------------------------------------------------------------------------------------------


def test_transform_wrench_explicit_form_and_pinocchio(rng: np.random.Generator) -> None:
    for _ in range(100):
        T_a_b = random_transform(rng)
        F_b = rng.normal(size=6)
        F_a = forces.transform_wrench(T_a_b, F_b)
        R, p = T_a_b[:3, :3], T_a_b[:3, 3]
        np.testing.assert_allclose(F_a[:3], R @ F_b[:3], atol=TOL)
        np.testing.assert_allclose(F_a[3:], R @ F_b[3:] + np.cross(p, R @ F_b[:3]), atol=TOL)
        np.testing.assert_allclose(F_a, pin.SE3(T_a_b).act(pin.Force(F_b)).vector, atol=TOL)
        X = forces.wrench_transform_matrix(T_a_b)
        np.testing.assert_allclose(X, pin.SE3(T_a_b).dualAction, atol=TOL)
        np.testing.assert_allclose(X @ F_b, F_a, atol=TOL)


def test_the_notes_jacobian_transpose_form_and_power_invariance(rng: np.random.Generator) -> None:
    """^A F = (^A_B J)ᵀ ^B F with ^A_B J = adjoint(T_b_a): twists at A → the same motion at B."""
    for _ in range(100):
        T_a_b = random_transform(rng)
        J_ab = rep.adjoint(rep.invert_transform(T_a_b))
        F_b = rng.normal(size=6)
        F_a = forces.transform_wrench(T_a_b, F_b)
        np.testing.assert_allclose(F_a, J_ab.T @ F_b, atol=TOL)
        np.testing.assert_allclose(
            forces.wrench_transform_matrix(T_a_b), np.linalg.inv(rep.adjoint(T_a_b)).T, atol=1e-10
        )
        # Power does not depend on the frame: F_aᵀ ξ_a = F_bᵀ ξ_b for the same rigid-body motion.
        xi_a = rng.normal(size=6)
        xi_b = J_ab @ xi_a
        assert abs(F_a @ xi_a - F_b @ xi_b) < TOL * 10


def test_transform_of_a_point_force_is_r_cross_f(rng: np.random.Generator) -> None:
    """A force f at a point r of a rigid body (in B) seen from A: the moment is (T r) × (R f)."""
    for _ in range(50):
        T_a_b = random_transform(rng)
        r_b, f_b = rng.normal(size=3), rng.normal(size=3)
        F_b = forces.wrench_from_point_force(r_b, f_b)
        np.testing.assert_allclose(F_b, np.r_[f_b, np.cross(r_b, f_b)], atol=TOL)
        r_a = (T_a_b @ np.r_[r_b, 1.0])[:3]
        f_a = T_a_b[:3, :3] @ f_b
        np.testing.assert_allclose(forces.transform_wrench(T_a_b, F_b), np.r_[f_a, np.cross(r_a, f_a)], atol=TOL)
        # Sliding the force along its line of action changes nothing.
        F_slid = forces.wrench_from_point_force(r_b + 0.7 * f_b, f_b)
        np.testing.assert_allclose(F_slid, F_b, atol=TOL)


def test_transform_wrench_composes_and_inverts(rng: np.random.Generator) -> None:
    T_a_b, T_b_c = random_transform(rng), random_transform(rng)
    F_c = rng.normal(size=6)
    via_b = forces.transform_wrench(T_a_b, forces.transform_wrench(T_b_c, F_c))
    np.testing.assert_allclose(via_b, forces.transform_wrench(T_a_b @ T_b_c, F_c), atol=TOL)
    back = forces.transform_wrench(rep.invert_transform(T_a_b), forces.transform_wrench(T_a_b, F_c))
    np.testing.assert_allclose(back, F_c, atol=TOL)
    out = np.empty(6)
    assert forces.transform_wrench(T_a_b, F_c, out=out) is out


# ------------------------------------------------------------------------------------------------
# τ = Jᵀ F
# ------------------------------------------------------------------------------------------------


def test_joint_torque_from_wrench_by_virtual_work(rng: np.random.Generator) -> None:
    """For a planar 2-link arm with a tip force, τ = Jᵀ F equals the virtual-work derivative of F·x(q)."""
    l1, l2 = 0.7, 0.4
    chain = DHChain([[l1, 0.0, 0.0, 0.0], [l2, 0.0, 0.0, 0.0]])
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, size=2)
        F = np.r_[rng.normal(size=3), rng.normal(size=3)]  # [f; m] at the tip, base axes
        # Geometric Jacobian at the tip in base axes, rows [v; ω].
        frames = chain.frame_transforms(q)
        tip = frames[-1][:3, 3]
        J = np.zeros((6, 2))
        for i in range(2):
            z, o = frames[i][:3, 2], frames[i][:3, 3]
            J[:3, i] = np.cross(z, tip - o)
            J[3:, i] = z
        tau = forces.joint_torque_from_wrench(J, F)
        # Virtual work: τ_i = F · ∂(pose)/∂q_i, by central differences of the tip position and angle.
        h = 1e-6
        tau_fd = np.empty(2)
        for i in range(2):
            dq = np.zeros(2)
            dq[i] = h
            Tp, Tm = chain.transform(q + dq), chain.transform(q - dq)
            dx = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dw = rep.so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
            tau_fd[i] = F[:3] @ dx + F[3:] @ dw
        np.testing.assert_allclose(tau, tau_fd, atol=1e-8)
        out = np.empty(2)
        assert forces.joint_torque_from_wrench(J, F, out=out) is out


# ------------------------------------------------------------------------------------------------
# Strain-gauge wrist
# ------------------------------------------------------------------------------------------------


def test_default_calibration_structure() -> None:
    R_w = forces.default_gauge_calibration()
    assert R_w.shape == (6, 8)
    assert np.linalg.matrix_rank(R_w) == 6
    assert abs(np.linalg.cond(R_w) - math.sqrt(2) / 0.05) < 1e-9
    # Each column is a unit line force [n; r × n] with r on the 5 cm circle, perpendicular to n.
    for n, m in zip(R_w[:3].T, R_w[3:].T, strict=True):
        assert abs(np.linalg.norm(n) - 1.0) < TOL
        assert abs(n @ m) < TOL  # Plücker condition: the gauge's line passes at a distance |m|
        assert abs(np.linalg.norm(m) - 0.05) < TOL
    # A pure z force loads the 4 axial gauges equally (minimum-norm split).
    wrist = forces.StrainGaugeWrist(R_w)
    W = wrist.gauges_from_wrench([0, 0, 8.0, 0, 0, 0])
    np.testing.assert_allclose(W, [2.0, 0.0] * 4, atol=TOL)


@pytest.mark.parametrize("k", [6, 8, 12])
def test_perturbed_calibration_is_seeded_and_full_rank(k: int) -> None:
    a = forces.default_gauge_calibration(k, seed=7)
    np.testing.assert_array_equal(a, forces.default_gauge_calibration(k, seed=7))
    assert not np.array_equal(a, forces.default_gauge_calibration(k, seed=8))
    assert np.linalg.matrix_rank(a) == 6
    assert np.linalg.cond(a) < 40.0
    assert np.max(np.abs(a - forces.default_gauge_calibration(k))) < 0.1


@pytest.mark.parametrize("seed", [None, 3])
def test_wrench_gauges_round_trip(seed: int | None, rng: np.random.Generator) -> None:
    offsets = rng.normal(scale=0.5, size=8)
    wrist = forces.StrainGaugeWrist(forces.default_gauge_calibration(8, seed=seed), offsets)
    for _ in range(50):
        F = rng.normal(scale=[20, 20, 20, 2, 2, 2])
        W = wrist.gauges_from_wrench(F)
        np.testing.assert_allclose(wrist.wrench_from_gauges(W), F, atol=1e-11)
        np.testing.assert_allclose(wrist.wrench_from_gauges(offsets), np.zeros(6), atol=0)
    out6, out8 = np.empty(6), np.empty(8)
    assert wrist.gauges_from_wrench(np.ones(6), out=out8) is out8
    assert wrist.wrench_from_gauges(out8, out=out6) is out6


def test_gauge_noise_propagates_through_calibration(rng: np.random.Generator) -> None:
    R_w = forces.default_gauge_calibration(8, seed=1)
    wrist = forces.StrainGaugeWrist(R_w)
    W = wrist.gauges_from_wrench([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    # Linear: a reading perturbation n gives exactly R_w n.
    n = rng.normal(size=8)
    np.testing.assert_allclose(wrist.wrench_from_gauges(W + n) - wrist.wrench_from_gauges(W), R_w @ n, atol=TOL)
    # Statistically: white noise σ on every gauge gives covariance σ² R_w R_wᵀ.
    sigma, samples = 0.05, 20000
    noise = rng.normal(scale=sigma, size=(samples, 8))
    errors = np.array([wrist.wrench_from_gauges(W + e) for e in noise[:2000]]) - wrist.wrench_from_gauges(W)
    errors = np.vstack([errors, noise[2000:] @ R_w.T])  # the same linear map, vectorised
    cov = errors.T @ errors / samples
    expected = sigma**2 * R_w @ R_w.T
    np.testing.assert_allclose(np.diag(cov), np.diag(expected), rtol=0.05)
    np.testing.assert_allclose(cov, expected, atol=0.05 * np.max(np.diag(expected)))


@pytest.mark.parametrize(
    ("calibration", "offsets", "key"),
    [
        (np.ones((6, 5)), None, "calibration"),
        (np.ones((5, 8)), None, "calibration"),
        (np.ones((6, 8)), None, "calibration"),  # rank 1
        (np.full((6, 8), math.nan), None, "calibration"),
        (forces.default_gauge_calibration(), np.zeros(7), "offsets"),
        (forces.default_gauge_calibration(), np.full(8, math.inf), "offsets"),
    ],
)
def test_wrist_validation_names_the_key(calibration: np.ndarray, offsets: np.ndarray | None, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        forces.StrainGaugeWrist(calibration, offsets)
    assert err.value.key == key


@pytest.mark.parametrize(("k", "radius", "key"), [(5, 0.05, "k"), (7, 0.05, "k"), (4, 0.05, "k"), (8, 0.0, "radius_m")])
def test_default_calibration_validation(k: int, radius: float, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        forces.default_gauge_calibration(k, radius_m=radius)
    assert err.value.key == key
