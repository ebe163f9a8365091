"""Payload estimation (NIST TN 1258 §2.4.3) against the simulated arm (MuJoCo) carrying a known payload.

The Panda (no friction in its table) runs in MuJoCo with a payload on its tool body, under a PD +
gravity controller (nominal model, payload unknown to it) tracking sinusoids on every joint. The
estimator gets what the world model would: θ, θ̇ from the plant, θ̈ by finite differences of θ̇, and
the applied torque τ_act with 0.02 N m of white noise. Tolerances: mass within 2 %, centre of mass
within 5 mm (tool frame), after 3 s and again 3 s after the payload changes mid-run.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import nasrem
from nasrem.description.mjcf import TOOL_BODY, MjcfOptions, load_plant
from nasrem.wm.payload import PayloadEstimator, PayloadRegressorFilter

MASS_REL_TOL = 0.02
COM_TOL_M = 0.005
FIRST = (2.0, np.array([0.0, 0.0, 0.05]))
SECOND = (1.0, np.array([0.03, -0.02, 0.08]))


@pytest.fixture(scope="module")
def panda():
    return nasrem.load_robot("panda")


# The excitation of both plant simulations: every joint on its own sine about Q_HOME, tracked by PD
# with gravity compensation.
Q_HOME = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
AMP = np.array([0.5, 0.4, 0.5, 0.4, 0.6, 0.5, 0.8])
W = 2 * np.pi * np.array([0.3, 0.45, 0.35, 0.5, 0.55, 0.4, 0.6])  # [rad/s]
PHASE = np.arange(7.0)
KP = np.array([400, 400, 400, 300, 100, 100, 50.0])
KV = 2 * np.sqrt(KP) * np.array([1.5, 1.5, 1.0, 1.0, 0.3, 0.3, 0.2])


def _drive(panda, d, t: float) -> None:
    """Set the plant's control to track the excitation at time ``t`` [s]."""
    q_d = Q_HOME + AMP * np.sin(W * t + PHASE)
    qd_d = AMP * W * np.cos(W * t + PHASE)
    d.ctrl[:] = KP * (q_d - d.qpos) + KV * (qd_d - d.qvel) + panda.gravity(d.qpos)


def run_plant(panda, estimator, T_change=3.0, T_end=6.0, update_every=2):
    """Simulate, feed the estimator, return the estimates just before the change and at the end."""
    mass, com = FIRST
    m = load_plant(panda.description, MjcfOptions(payload_mass_kg=mass, payload_com_m=tuple(com)))
    d = mujoco.MjData(m)
    h = m.opt.timestep
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, TOOL_BODY)
    d.qpos[:] = Q_HOME + AMP * np.sin(PHASE)
    rng = np.random.default_rng(0)
    before = None
    for k in range(round(T_end / h)):
        t = k * h
        if k == round(T_change / h):
            before = (estimator.mass_kg, estimator.com_m)
            m.body_mass[bid] = SECOND[0]
            m.body_ipos[bid] = SECOND[1]
            m.body_inertia[bid] = 1e-6 * SECOND[0]
        _drive(panda, d, t)
        mujoco.mj_forward(m, d)
        q, qd, tau = d.qpos.copy(), d.qvel.copy(), d.qfrc_actuator.copy()
        mujoco.mj_step(m, d)
        if k % update_every == 0:
            qdd = (d.qvel - qd) / h  # finite difference of the plant's velocity over the step
            estimator.update(q, qd, qdd, tau + rng.normal(0.0, 0.02, 7))
    return before, (estimator.mass_kg, estimator.com_m)


def _check(estimate, truth, label):
    (m_hat, c_hat), (m_true, c_true) = estimate, truth
    print(f"{label}: mass {m_hat:.4f} kg (true {m_true}), com {np.round(c_hat, 4)} m (true {c_true})")
    assert abs(m_hat - m_true) < MASS_REL_TOL * m_true, label
    assert np.linalg.norm(c_hat - c_true) < COM_TOL_M, label


@pytest.mark.parametrize(("estimate_inertia", "forgetting"), [(True, 0.995), (False, 0.99)])
def test_converges_and_follows_a_payload_change(panda, estimate_inertia, forgetting):
    """10-parameter fit (mass, first moments, inertia) and 4-parameter point-mass fit."""
    est = PayloadEstimator(panda, forgetting=forgetting, estimate_inertia=estimate_inertia)
    before, after = run_plant(panda, est)
    _check(before, FIRST, f"inertia={estimate_inertia} before change")
    _check(after, SECOND, f"inertia={estimate_inertia} after change")
    assert est.samples == 3000
    assert est.covariance.shape == (est.n_params, est.n_params)
    assert np.allclose(est.covariance, est.covariance.T)


def test_noise_free_static_regressor_identity(panda):
    """Y_N Δπ reproduces the torque of a payload added to the Pinocchio model itself (1e-10)."""
    model = pin.Model(panda.model)
    payload = pin.Inertia(1.5, np.array([0.01, 0.02, 0.2]), np.diag([0.01, 0.02, 0.005]))
    model.inertias[model.njoints - 1] = model.inertias[model.njoints - 1] + payload
    data = model.createData()
    est = PayloadEstimator(panda, forgetting=1.0, initial_covariance=1e6)
    rng = np.random.default_rng(1)
    for _ in range(60):
        q, qd, qdd = rng.uniform(-1.5, 1.5, (3, 7))
        est.update(q, qd, qdd, pin.rnea(model, data, q, qd, qdd))
    assert est.parameters == pytest.approx(payload.toDynamicParameters(), abs=1e-6)
    assert est.mass_kg == pytest.approx(1.5, abs=1e-8)
    T = est.T_joint_tool
    c_tool = T[:3, :3].T @ (np.array([0.01, 0.02, 0.2]) - T[:3, 3])
    assert np.allclose(est.com_m, c_tool, atol=1e-8)
    assert est.inertia_joint is not None


def test_bad_inputs_name_what_is_wrong(panda):
    with pytest.raises(ValueError, match=r"forgetting factor must be in \(0, 1\]"):
        PayloadEstimator(panda, forgetting=1.5)
    with pytest.raises(ValueError, match="initial_covariance must be finite and > 0"):
        PayloadEstimator(panda, initial_covariance=0.0)
    est = PayloadEstimator(panda)
    z = np.zeros(7)
    with pytest.raises(ValueError, match=r"tau: expected a joint vector of shape \(7,\), got \(6,\)"):
        est.update(z, z, z, np.zeros(6))
    with pytest.raises(ValueError, match="tau must be finite"):
        est.update(z, z, z, np.full(7, np.nan))
    assert est.samples == 0 and est.mass_kg == 0.0 and np.array_equal(est.com_m, np.zeros(3))


# ---- the parallel-filtered regressor (what the dynamics process feeds the estimator) ---------------
def _payload_model(panda, payload: pin.Inertia) -> tuple[pin.Model, pin.Data]:
    model = pin.Model(panda.model)
    model.inertias[model.njoints - 1] = model.inertias[model.njoints - 1] + payload
    return model, model.createData()


def _smooth_samples(panda, payload: pin.Inertia, n: int = 600, dt: float = 1e-3):
    """θ, θ̇ of sinusoids on every joint and τ_k = RNEA with the payload at θ̈_k = (θ̇_{k+1} - θ̇_k) / Δt."""
    model, data = _payload_model(panda, payload)
    t = np.arange(n + 1)[:, None] * dt
    w = 2 * np.pi * np.linspace(0.3, 0.9, 7)
    q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]) + 0.5 * np.sin(w * t + np.arange(7))
    qd = 0.5 * w * np.cos(w * t + np.arange(7))
    qdd = np.diff(qd, axis=0) / dt
    tau = np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(n)])
    return q[: n + 1], qd[: n + 1], np.vstack([tau, tau[-1:]])


def test_parallel_filtering_keeps_y_equal_to_Y_dpi_and_blocks_do_not_matter(panda):
    """H[y] = H[Y_N] Δπ to 1e-9 after every block (the equation is linear in θ̈, so the filter keeps it,
    lag and all), and the filtered pair does not depend on how the samples were split into blocks."""
    payload = pin.Inertia(1.5, np.array([0.01, 0.02, 0.2]), np.diag([0.01, 0.02, 0.005]))
    dpi = payload.toDynamicParameters()
    q, qd, tau = _smooth_samples(panda, payload)
    pairs = {}
    for block in (1, 7, 12, 601):
        f = PayloadRegressorFilter(panda, 1e-3, 5.0, max_block=256)
        for a in range(0, len(q), block):
            if f.add(q[a : a + block], qd[a : a + block], tau[a : a + block]):
                assert np.abs(f.y - f.Y @ dpi).max() < 1e-9 * max(1.0, np.abs(f.y).max())
        assert f.samples == len(q) - 1  # the newest sample waits for its successor's θ̇
        pairs[block] = (f.Y.copy(), f.y.copy())
    for Y, y in pairs.values():
        assert np.allclose(Y, pairs[1][0], atol=1e-12) and np.allclose(y, pairs[1][1], atol=1e-12)
    assert np.abs(pairs[1][1]).max() > 0.5  # the payload's torque is there, not filtered away


def test_filter_reset_drops_the_pending_sample_and_bad_inputs_are_named(panda):
    f = PayloadRegressorFilter(panda, 1e-3, 5.0)
    z = np.zeros((3, 7))
    assert f.add(z, z, z) == 2 and f.add(z[:1], z[:1], z[:1]) == 1
    f.reset()
    assert f.add(z, z, z) == 2  # the first sample after a reset waits for the second
    with pytest.raises(ValueError, match=r"cutoff_hz must be in \(0, 500\)"):
        PayloadRegressorFilter(panda, 1e-3, 600.0)
    with pytest.raises(ValueError, match=r"expected equal shapes \(M, 7\)"):
        f.add(z, z, np.zeros((3, 6)))
    with pytest.raises(ValueError, match="must be finite"):
        f.add(z, np.full((3, 7), np.nan), z)


def _plant_samples(panda, seconds: float = 6.0):
    """The MuJoCo arm of :func:`run_plant` with FIRST's payload: θ, θ̇ + 0.002 rad/s noise (the config's
    velocity sensor), and the applied τ_act of each step (exact, as the executor's command is)."""
    mass, com = FIRST
    m = load_plant(panda.description, MjcfOptions(payload_mass_kg=mass, payload_com_m=tuple(com)))
    d = mujoco.MjData(m)
    h = m.opt.timestep
    d.qpos[:] = Q_HOME + AMP * np.sin(PHASE)
    steps = round(seconds / h)
    q, qd, tau = np.zeros((3, steps, 7))
    for k in range(steps):
        _drive(panda, d, k * h)
        mujoco.mj_forward(m, d)
        q[k], qd[k], tau[k] = d.qpos, d.qvel, d.qfrc_actuator  # the torque applied (the motors clip ctrl)
        mujoco.mj_step(m, d)
    return q, qd + np.random.default_rng(3).normal(0.0, 0.002, qd.shape), tau, h


def test_filtered_regressor_survives_the_velocity_noise_that_breaks_raw_differences(panda):
    """θ̈ from raw differences of a 0.002 rad/s-noisy θ̇ (2.8 rad/s² of noise) biases the fit beyond use;
    the parallel-filtered regressor, one RLS step per 12 samples as in the dynamics process, gets the
    mass within 2 % and the centre of mass within 5 mm."""
    q, qd, tau, h = _plant_samples(panda)
    raw = PayloadEstimator(panda, forgetting=0.9995, estimate_inertia=False)
    qdd = np.diff(qd, axis=0) / h
    for k in range(len(qdd)):
        raw.update(q[k], qd[k], qdd[k], tau[k])
    raw_com_error = np.linalg.norm(raw.com_m - FIRST[1])
    print(f"raw differences: mass {raw.mass_kg:.3f} kg, com error {raw_com_error * 1e3:.0f} mm")
    assert abs(raw.mass_kg - FIRST[0]) > 0.1 * FIRST[0] or raw_com_error > 0.05
    est = PayloadEstimator(panda, forgetting=0.995, estimate_inertia=False)
    f = PayloadRegressorFilter(panda, h, 5.0)
    for a in range(0, len(q), 12):
        if f.add(q[a : a + 12], qd[a : a + 12], tau[a : a + 12]):
            est.update_regressor(f.Y, f.y)
    _check((est.mass_kg, est.com_m), FIRST, "filtered")
