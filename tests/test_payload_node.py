"""The dynamics process estimates an unknown payload from τ_act (NIST TN 1258 §2.4.3), in a lockstep run.

``configs/panda_redundant.yaml`` with a 2 kg payload 5 cm beyond the tool point (the plant carries it, the
model does not). The dynamics process reads the executor's history (SP's θ, θ̇ and τ_act of every servo
sample), filters the payload regressor and torque in parallel and takes one RLS step per 12 ms period.

Reference: the library estimator fed the arm's exact state and θ̈ (the plant's ground truth, which only
this test reads) on the same run: it gets the centre of mass to a fraction of a millimetre, so the path
excites every first moment. Under the config's sensor noise (θ̇: 0.002 rad/s) the process gets the mass
within 1 % and the centre of mass within 8 mm: the tool points down the whole path, so the moment along
it (c_z) shows only in the inertial torques, not in gravity's, and its estimate spreads by a few mm over
noise seeds (plant.seed 1-4: 3.1, 0.5, 0.5, 0.6 mm); c_x and c_y, seen in gravity's torques, within 1 mm.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import nasrem
from nasrem.config import load_config
from nasrem.run import run, run_duration_s
from nasrem.wm.payload import PayloadEstimator

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
MASS_KG, COM_M = 2.0, np.array([0.0, 0.0, 0.05])


@pytest.fixture(scope="module")
def payload_run() -> tuple[dict[str, Any], np.ndarray]:
    overrides = ["wm.payload.estimate=true", f"plant.payload_mass_kg={MASS_KG}", "plant.payload_com_m=[0, 0, 0.05]"]
    cfg = load_config(CONFIGS / "panda_redundant.yaml", overrides)
    cfg["clock"] = "lockstep"
    captured: dict[str, np.ndarray] = {}

    def keep_truth(sup: Any, mon: Any, summary: dict[str, Any]) -> None:
        r = sup.gds.ring_reader("hist.hw", start="oldest")
        buf = r.new_buffer(summary["arm_samples"] + 10)
        n, lost = r.read_new(buf)
        assert lost == 0
        captured["hw"] = buf[:n].copy()

    s = run(cfg, run_duration_s(cfg, None), quiet=True, on_end=keep_truth)
    assert s["exit_code"] == 0, s["stop_reason"]
    assert s["samples_lost"] == {"hist.hw": 0, "hist.servo": 0}
    return s, captured["hw"]


@pytest.mark.slow
def test_the_dynamics_process_estimates_mass_and_centre_of_mass(payload_run) -> None:
    s, _ = payload_run
    p = s["payload"]
    print(p)
    assert p["estimated_mass_kg"] == pytest.approx(MASS_KG, rel=0.01), p
    assert p["com_error_m"] < 0.008, p
    assert np.abs(np.array(p["estimated_com_m"][:2]) - COM_M[:2]).max() < 0.001, p
    assert p["com_error_m"] == pytest.approx(np.linalg.norm(np.array(p["estimated_com_m"]) - COM_M), abs=2e-4)


@pytest.mark.slow
def test_the_run_excites_the_centre_of_mass_exact_data_reference(payload_run) -> None:
    """The library estimator on the plant's exact data of the same run: τ applied over [t_k, t_k+1]
    (hist.hw's next sample) and θ̈ of the plant's own velocity over that step."""
    _, hw = payload_run
    est = PayloadEstimator(nasrem.load_robot("panda"), forgetting=0.999, estimate_inertia=False)
    q, qd = hw["q_true"], hw["qd_true"]
    qdd = np.diff(qd, axis=0) * 1000.0  # [rad/s²] at servo.rate_hz 1000
    tau = hw["tau_applied"][1:]
    for k in range(len(qdd)):
        est.update(q[k], qd[k], qdd[k], tau[k])
    print(f"exact data: mass {est.mass_kg:.5f} kg, com {np.round(est.com_m * 1e3, 2)} mm")
    assert est.mass_kg == pytest.approx(MASS_KG, rel=1e-3)
    assert np.linalg.norm(est.com_m - COM_M) < 5e-4
