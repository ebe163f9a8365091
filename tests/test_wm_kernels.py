"""The kinematics support's compiled inverse against the LAPACK formulation it replaced, call by call.

The SVD references of ``tests/test_inverses.py`` check :class:`~nasrem.wm.inverses.InverseSupport`
(now the kernel) against the mathematics; this file checks it against the numpy/LAPACK calls it
replaced (``potrf`` / ``potrs`` and BLAS products), on the shipped arms' Jacobians. The two add in
different orders, so they agree to the rounding of the Cholesky route: J_inv to max(1e-12, 45 ε κ) of
its scale, κ = κ(J Jᵀ + λI) (measured on these states ≤ 5.7 ε κ, the Panda; N ≤ 1.6 ε κ |J|), w to
1e-12 relative away from singularities (measured ≤ 3.6e-13, the Stanford arm).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg as sla

import nasrem
from nasrem.wm.inverses import InverseSupport, singularity_robust_lambda
from nasrem.wm.kernels import cholesky_lower, singularity_robust_inverse
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics

W0, LAMBDA_MAX = 0.01, 0.02


def lapack_inverse(J: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """w, λ, J_inv, N the way the support computed them before the kernel."""
    potrf, potrs = sla.get_lapack_funcs(("potrf", "potrs"), (J,))
    JJt = J @ J.T
    L, info = potrf(np.asfortranarray(JJt), 1, 0, 0)
    w = math.prod(np.diag(L).tolist()) if info == 0 else 0.0
    lam = singularity_robust_lambda(w, W0, LAMBDA_MAX)
    if lam > 0.0:
        L, info = potrf(np.asfortranarray(JJt + lam * np.eye(J.shape[0])), 1, 0, 0)
    assert info == 0
    X = potrs(L, np.asfortranarray(J), 1)[0]
    return w, lam, X.T, np.eye(J.shape[1]) - X.T @ J


@pytest.mark.parametrize(("name", "kind"), [("puma560", "world"), ("panda", "world"), ("stanford", "end_effector")])
def test_the_kernel_is_the_lapack_formulation_on_random_states(name: str, kind: str) -> None:
    robot = nasrem.load_robot(name)
    kin = CzKinematics(robot, CoordinateSystem.for_robot(robot, kind))
    s = InverseSupport(6, robot.dof, w0=W0, lambda_max=LAMBDA_MAX)
    rng = np.random.default_rng(11)
    damped = 0
    for _ in range(300):
        kin.update(rng.uniform(robot.lower * 0.95, robot.upper * 0.95), np.zeros(robot.dof))
        s.update(kin.J)
        w, lam, J_inv, N = lapack_inverse(kin.J)
        sigma = np.linalg.svd(kin.J, compute_uv=False)
        kappa = (sigma[0] ** 2 + lam) / (sigma[-1] ** 2 + lam)
        tol = max(1e-12, 1e-14 * kappa) * max(1.0, np.abs(J_inv).max())
        np.testing.assert_allclose(s.J_inv, J_inv, rtol=0, atol=tol)
        np.testing.assert_allclose(s.N, N, rtol=0, atol=tol * max(1.0, np.abs(kin.J).max()))
        if w >= W0:
            assert s.w == pytest.approx(w, rel=1e-12) and s.lam == lam == 0.0
        else:  # w from a nearly singular factor: its rounding is ε κ(J)², λ follows it
            assert s.w == pytest.approx(w, rel=max(1e-12, 4e-16 * (sigma[0] / sigma[-1]) ** 2), abs=1e-15)
            assert s.lam == pytest.approx(lam, abs=4 * LAMBDA_MAX / W0 * abs(s.w - w) + 1e-15)
            damped += 1
    assert 0 < damped < 300  # both branches taken (13-62 of the 300 states are damped)


def test_the_kernel_takes_strided_views_and_leaves_its_outputs_on_a_refusal() -> None:
    """A record's fields and a transposed view are not C-contiguous arrays of their own: same results.
    A rank loss without damping returns ok = 0 with J_inv and N untouched (the caller raises)."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(6, 7))
    record = np.zeros((), dtype=[("J", "f8", (6, 7)), ("J_inv", "f8", (7, 6)), ("N", "f8", (7, 7))])
    record["J"] = J
    into = [np.zeros((6, 6)), np.zeros((6, 6))]
    w1, lam1, ok1 = singularity_robust_inverse(record["J"], W0, LAMBDA_MAX, *into, record["J_inv"], record["N"])
    J_inv_t = np.zeros((6, 7)).T  # an F-ordered (7, 6) view
    N = np.zeros((7, 7))
    w2, lam2, ok2 = singularity_robust_inverse(np.asfortranarray(J), W0, LAMBDA_MAX, *into, J_inv_t, N)
    assert ok1 == ok2 == 1.0 and w1 == w2 and lam1 == lam2
    np.testing.assert_array_equal(record["J_inv"], J_inv_t)
    np.testing.assert_array_equal(record["N"], N)
    J[5] = 0.0
    before = J_inv_t.copy()
    w, lam, ok = singularity_robust_inverse(J, W0, 0.0, *into, J_inv_t, N)
    assert (w, lam, ok) == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(J_inv_t, before)


def test_the_factor_is_choleskys_and_refuses_what_is_not_positive_definite() -> None:
    rng = np.random.default_rng(6)
    B = rng.normal(size=(6, 6))
    A = B @ B.T + 0.1 * np.eye(6)
    L = np.zeros((6, 6))
    assert cholesky_lower(A, 0.5, L)
    np.testing.assert_allclose(np.tril(L), np.linalg.cholesky(A + 0.5 * np.eye(6)), rtol=1e-13, atol=1e-14)
    A[3, 3] = -1.0
    assert not cholesky_lower(A, 0.0, L)
    A[3, 3] = np.nan
    assert not cholesky_lower(A, 0.0, L)


def test_the_kernel_is_loaded_with_the_node_modules_not_in_a_cycle() -> None:
    """The executor builds a support in a cycle when C_o changes (and the kinematics node when the task
    rows do); a kernel's first load in a process takes 0.1-0.3 s, a stall the overload supervisor
    answers with a hold. So importing the node modules (what the fork server preloads) loads every
    kernel: World Modeling's, the executor's (:mod:`nasrem.td.kernels`) and the arm's
    (:mod:`nasrem.hw.kernels`)."""
    code = (
        "import sys; import nasrem.td.td_node, nasrem.wm.nodes.kinematics_node, nasrem.hw.arm_node; "
        "from numba.core.registry import CPUDispatcher; "
        "mods = [sys.modules.get(f'nasrem.{m}.kernels') for m in ('wm', 'td', 'hw')]; "
        "print(*[m is not None and all(len(f.overloads) == 1 for f in vars(m).values() "
        "if isinstance(f, CPUDispatcher)) for m in mods])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.split() == ["True"] * 3  # loaded, each kernel with its one declared signature
