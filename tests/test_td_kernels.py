"""The executor's compiled kernels against the numpy formulation they replaced, cycle by cycle.

- The demand's tail (τ_avd, the bumpless blend, the saturation count, the clip) is elementwise in the
  same order of operations: equal to the bit, NaN demands included.
- The computed torque's two matrix-vector products A v and C θ̇ add left to right where BLAS uses its
  own order: the torque agrees with the numpy path to 1e-12 of |A| |v| + |C| |θ̇| (the rounding of an
  N-term sum is ~N ε of that; measured ≤ 3.3e-16 of it on these inputs), and e, ė to the bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from nasrem.config.sections import GainsConfig, section_of
from nasrem.config.validation import validate_section
from nasrem.interfaces.vocabulary import HoldReason
from nasrem.td.executor import ServoExecutor, ServoInputs
from nasrem.td.kernels import limit_demand
from nasrem.wm.control import computed_torque

N = 6
DT = 0.001
GAINS = {
    "kp": [400.0, 300.0, 200.0, 500.0, 450.0, 350.0],
    "kv": [40.0, 35.0, 30.0, 45.0, 42.0, 37.0],
    "pd_kp": [1000.0] * N,
    "pd_kv": [50.0] * N,
}
TYPED_GAINS: GainsConfig = section_of(GainsConfig, validate_section("td", {"gains": GAINS})["gains"])
LIMITS = np.array([100.0, 80.0, 60.0, 30.0, 20.0, 10.0])


def random_inputs(rng: np.random.Generator, x: ServoInputs, scale: float) -> None:
    x.q[:] = rng.uniform(-2, 2, N)
    x.qd[:] = rng.uniform(-2, 2, N)
    x.q_d[:] = x.q + rng.normal(scale=0.01, size=N)
    x.qd_d[:] = x.qd + rng.normal(scale=0.1, size=N)
    x.qdd_d[:] = rng.normal(size=N)
    M = rng.normal(size=(N, N))
    x.A[:] = M @ M.T + N * np.eye(N)
    x.C[:] = rng.normal(size=(N, N))
    x.g[:] = rng.normal(scale=20, size=N)
    x.friction[:] = rng.normal(size=N)
    x.tau_avd[:] = rng.normal(scale=scale, size=N)


def numpy_computed_torque(e: ServoExecutor, x: ServoInputs) -> np.ndarray:
    """The law as numpy calls, as the executor made it before the kernel."""
    err, derr, b = x.q_d - x.q, x.qd_d - x.qd, np.dot(x.C, x.qd)
    return computed_torque(x.A, b, x.g, err, derr, x.qdd_d, e.kp, e.kv, x.friction)


def test_the_compiled_computed_torque_is_the_numpy_law() -> None:
    rng = np.random.default_rng(1)
    e = ServoExecutor(N, "computed_torque", TYPED_GAINS, LIMITS * 1e6, np.ones(N), np.zeros(N), DT)
    assert e._diagonal_gains
    x = ServoInputs(N)
    worst = 0.0
    for _ in range(500):
        random_inputs(rng, x, 0.0)
        tau = e.compute(x, HoldReason.NONE).copy()
        want = numpy_computed_torque(e, x)
        v = e.kp * (x.q_d - x.q) + e.kv * (x.qd_d - x.qd) + x.qdd_d
        scale = np.abs(x.A) @ np.abs(v) + np.abs(x.C) @ np.abs(x.qd) + np.abs(x.g) + np.abs(x.friction)
        np.testing.assert_allclose(tau, want, rtol=0, atol=1e-12 * scale.max())
        worst = max(worst, float((np.abs(tau - want) / scale).max()))
        np.testing.assert_array_equal(e.e, x.q_d - x.q)
        np.testing.assert_array_equal(e.ed, x.qd_d - x.qd)
    assert worst < 1e-15


def numpy_tail(
    demand: np.ndarray, tau_avd: np.ndarray, last: np.ndarray, offset: np.ndarray, start: bool, factor: float
) -> tuple[np.ndarray, bool]:
    """The tail as numpy calls (the executor's code before the kernel); updates ``last``, ``offset``."""
    demand = demand + tau_avd
    if start:
        np.subtract(last, demand, out=offset)
    if factor:
        demand += offset * factor
    last[:] = demand
    over = bool((np.abs(demand) > LIMITS).any())
    return np.maximum(np.minimum(demand, LIMITS), -LIMITS), over


@pytest.mark.parametrize("scale", [8.0, 200.0])  # now and then beyond the limits, and mostly
def test_the_compiled_tail_is_the_numpy_tail_to_the_bit(scale: float) -> None:
    rng = np.random.default_rng(2)
    last_k, offset_k, tau = np.zeros(N), np.zeros(N), np.zeros(N)
    last_n, offset_n = np.zeros(N), np.zeros(N)
    saturated = 0
    for i in range(400):
        demand = rng.normal(scale=scale, size=N)
        if i % 50 == 7:
            demand[i % N] = np.nan
        avd = rng.normal(size=N)
        start = i % 20 == 0
        factor = (20 - i % 20) / 20 if i % 40 < 20 else 0.0
        want, over_n = numpy_tail(demand, avd, last_n, offset_n, start, factor)
        d = demand.copy()
        over_k = limit_demand(d, avd, last_k, offset_k, start, factor, LIMITS, -LIMITS, tau)
        np.testing.assert_array_equal(tau, want)
        np.testing.assert_array_equal(last_k, last_n)
        np.testing.assert_array_equal(offset_k, offset_n)
        assert over_k == over_n
        saturated += over_k
    assert saturated > 0 and (saturated < 400 or scale > 100.0)


def test_one_gain_for_every_joint_takes_the_numpy_law() -> None:
    """``td.gains.kp: 400`` is one gain for all joints (a length-1 vector, broadcast): not the kernel's
    per-joint gains, so the executor computes the numpy law, to the bit."""
    one = dict(GAINS, kp=400.0, kv=40.0)
    gains = section_of(GainsConfig, validate_section("td", {"gains": one})["gains"])
    e = ServoExecutor(N, "computed_torque", gains, LIMITS * 1e6, np.ones(N), np.zeros(N), DT)
    assert not e._diagonal_gains
    x = ServoInputs(N)
    random_inputs(np.random.default_rng(3), x, 0.0)
    tau = e.compute(x, HoldReason.NONE)
    np.testing.assert_array_equal(tau, numpy_computed_torque(e, x))


def numpy_quintic(c: np.ndarray, tau: float) -> np.ndarray:
    """[p; v; a; j] at τ as the monomial basis and its derivatives times the coefficients (the planner's
    numpy formulation before the kernel)."""
    B = np.array(
        [
            [1, tau, tau**2, tau**3, tau**4, tau**5],
            [0, 1, 2 * tau, 3 * tau**2, 4 * tau**3, 5 * tau**4],
            [0, 0, 2, 6 * tau, 12 * tau**2, 20 * tau**3],
            [0, 0, 0, 6, 24 * tau, 60 * tau**2],
        ]
    )
    return B @ c


def test_the_compiled_quintic_is_the_basis_product() -> None:
    """Each of p, v, a, j to 1e-14 of the sum of its terms' magnitudes (measured ≤ 4.8e-16 of it)."""
    from nasrem.td.kernels import quintic_segment

    rng = np.random.default_rng(4)
    out = np.zeros((4, 7))
    for _ in range(300):
        c = rng.normal(size=(6, 7)) * rng.uniform(0.1, 100, size=(6, 1))
        tau = float(rng.uniform(0.0, 3.0))
        quintic_segment(c, tau, *out)
        want = numpy_quintic(c, tau)
        scale = numpy_quintic(np.abs(c), tau)
        np.testing.assert_array_less(np.abs(out - want), 1e-14 * scale + 1e-300)


def test_the_compiled_friction_is_numpys_to_the_bit() -> None:
    """The unsmoothed friction (joint-space laws): the kernel sums sym sign + asym |sign| + viscous θ̇ in
    numpy's order, with numpy's sign at 0, -0 and NaN; the smoothed one (Cartesian laws) stays numpy's."""
    from nasrem.wm.dynamics import FrictionModel

    rng = np.random.default_rng(5)
    f = FrictionModel(rng.uniform(0, 3, N), rng.uniform(0, 2, N), -rng.uniform(0, 2, N))
    out = np.zeros(N)
    for i in range(300):
        qd = rng.normal(size=N) * 10.0 ** rng.uniform(-12, 1, N)
        qd[i % N] = (0.0, -0.0, np.nan, 1e-320, -1e-320, 5.0)[i % 6]
        f.compute(qd, out)
        sign = np.sign(qd)
        want = f._neg_sym * sign
        want += f._neg_asym * np.abs(sign)
        want += f._neg_viscous * qd
        np.testing.assert_array_equal(out, want)
