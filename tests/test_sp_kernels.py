"""SP's compiled good-sample kernel against the numpy formulation it replaces, sample by sample.

The one difference allowed is the summation order of z_θ = K θ_m: the kernel adds left to right, BLAS
in its own order, so where the transmission couples joints the two may differ in the last bits. A
stable filter does not let that grow: on smooth motion at most 3e-16 rad in θ and 1.2e-12 rad/s in θ̇
(the velocity gain is ~1/dt); the bound checked here, with the suspect readings and restarts, is
1e-12 rad and 1e-9 rad/s, against encoder steps of 1.5e-6 rad. Without coupling every sum has one
term and the results are equal to the bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from nasrem.sp.joint_processing import FilterParameters, JointSensoryProcessing
from nasrem.wm.actuators import ActuatorTransmission

DT = 0.001
CPR = 65536.0
GEARS = np.array([62.6, -107.8, 53.7, 76.0, 71.9, 76.7])
LIMIT = 2.5


def numpy_process(sp: JointSensoryProcessing, counts: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> None:
    """The good-sample path as whole-array numpy operations (the formulation before the kernel)."""
    dt = sp.dt
    sp._z_qd[:] = qd
    sp._tau_meas[:] = tau
    np.isfinite(counts, out=sp._counts_finite)
    if np.count_nonzero(sp._counts_finite) != sp.n or not sp.initialised:
        sp._process_suspect(counts, dt)
        return
    sp.transmission.counts_to_joint(counts, sp.cpr, out=sp.q_raw)
    if not sp._predict_and_check(dt):
        sp._process_suspect(counts, dt)
        return
    sp._update()
    sp.tau[:] = sp._tau_meas
    if not sp._clean:
        sp._mark_clean()


def transmissions() -> dict[str, ActuatorTransmission]:
    wrist = np.eye(6)
    wrist[5, 4] = -0.0138  # a PUMA-like coupled wrist
    rng = np.random.default_rng(7)
    dense = np.eye(6) + 0.05 * rng.standard_normal((6, 6))
    return {
        "gears only": ActuatorTransmission(GEARS),
        "coupled wrist": ActuatorTransmission(GEARS, wrist),
        "dense coupling": ActuatorTransmission(GEARS, dense),
    }


@pytest.mark.parametrize(
    ("name", "atol"),
    [("gears only", (0.0, 0.0)), ("coupled wrist", (1e-12, 1e-9)), ("dense coupling", (1e-12, 1e-9))],
)
def test_the_kernel_gives_the_numpy_paths_numbers(name: str, atol: tuple[float, float]) -> None:
    tr = transmissions()[name]
    lower, upper = np.full(6, -LIMIT), np.full(6, LIMIT)
    kernel = JointSensoryProcessing(DT, tr, CPR, lower, upper, FilterParameters())
    reference = JointSensoryProcessing(DT, tr, CPR, lower, upper, FilterParameters())
    rng = np.random.default_rng(3)
    t = np.arange(600) * DT
    suspect = {50: "nan count", 51: "nan count", 200: "jump", 300: "nan velocity", 450: "beyond the limit"}
    for k, tk in enumerate(t):
        q = 0.8 * np.sin(2.0 * tk + np.arange(6))
        qd = 1.6 * np.cos(2.0 * tk + np.arange(6)) + 1e-3 * rng.standard_normal(6)
        tau = rng.standard_normal(6)
        counts = tr.joint_to_counts(q, CPR).astype(float) + rng.integers(-2, 3, 6)
        what = suspect.get(k)
        if what == "nan count":
            counts[k % 6] = np.nan
        elif what == "jump":
            counts[2] += 2e5
        elif what == "nan velocity":
            qd[1] = np.nan
        elif what == "beyond the limit":
            counts[0] = tr.joint_to_counts(np.full(6, 1.2 * LIMIT), CPR)[0]
        kernel.process(counts, qd, tau)
        numpy_process(reference, counts, qd, tau)
        for row, tol in enumerate(atol):  # θ [rad], θ̇ [rad/s]
            assert np.allclose(kernel.x[row], reference.x[row], rtol=0.0, atol=tol, equal_nan=True), (k, what)
        assert np.array_equal(kernel.tau, reference.tau, equal_nan=True), (k, what)
        assert kernel.valid.tolist() == reference.valid.tolist(), (k, what)
        assert kernel.reject_flags.tolist() == reference.reject_flags.tolist(), (k, what)
        assert kernel.fault == reference.fault
    # The suspect samples did take the per-reason path, and the good ones after them the kernel's.
    assert kernel.rejections_total == reference.rejections_total > 0
    assert kernel.valid.all()


def test_a_bad_reading_leaves_the_state_to_the_per_reason_path() -> None:
    tr = transmissions()["gears only"]
    sp = JointSensoryProcessing(DT, tr, CPR, np.full(6, -LIMIT), np.full(6, LIMIT), FilterParameters())
    q = np.full(6, 0.3)
    for _ in range(30):
        sp.process(tr.joint_to_counts(q, CPR).astype(float), np.zeros(6), np.zeros(6))
    x_before = sp.x.copy()
    counts = tr.joint_to_counts(q, CPR).astype(float)
    counts[4] = np.inf
    assert not sp._good_sample(counts, np.zeros(6), np.zeros(6), DT)
    assert np.array_equal(sp.x, x_before)  # the kernel refused before touching the state
    sp.process(counts, np.zeros(6), np.zeros(6))
    assert not sp.valid[4] and sp.valid[[0, 1, 2, 3, 5]].all()
