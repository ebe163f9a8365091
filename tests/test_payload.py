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
from nasrem.wm.payload import PayloadEstimator

MASS_REL_TOL = 0.02
COM_TOL_M = 0.005
FIRST = (2.0, np.array([0.0, 0.0, 0.05]))
SECOND = (1.0, np.array([0.03, -0.02, 0.08]))


@pytest.fixture(scope="module")
def panda():
    return nasrem.load_robot("panda")


def run_plant(panda, estimator, T_change=3.0, T_end=6.0, update_every=2):
    """Simulate, feed the estimator, return the estimates just before the change and at the end."""
    mass, com = FIRST
    m = load_plant(panda.description, MjcfOptions(payload_mass_kg=mass, payload_com_m=tuple(com)))
    d = mujoco.MjData(m)
    h = m.opt.timestep
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, TOOL_BODY)
    q_home = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    amp = np.array([0.5, 0.4, 0.5, 0.4, 0.6, 0.5, 0.8])
    w = 2 * np.pi * np.array([0.3, 0.45, 0.35, 0.5, 0.55, 0.4, 0.6])
    phase = np.arange(7.0)
    Kp = np.array([400, 400, 400, 300, 100, 100, 50.0])
    Kv = 2 * np.sqrt(Kp) * np.array([1.5, 1.5, 1.0, 1.0, 0.3, 0.3, 0.2])
    d.qpos[:] = q_home + amp * np.sin(phase)
    rng = np.random.default_rng(0)
    before = None
    for k in range(round(T_end / h)):
        t = k * h
        if k == round(T_change / h):
            before = (estimator.mass_kg, estimator.com_m)
            m.body_mass[bid] = SECOND[0]
            m.body_ipos[bid] = SECOND[1]
            m.body_inertia[bid] = 1e-6 * SECOND[0]
        q_d = q_home + amp * np.sin(w * t + phase)
        qd_d = amp * w * np.cos(w * t + phase)
        d.ctrl[:] = Kp * (q_d - d.qpos) + Kv * (qd_d - d.qvel) + panda.gravity(d.qpos)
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
