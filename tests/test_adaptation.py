"""Adaptive control closed (§2.4.3): the payload estimate folded into the dynamics terms, checked against
the terms of a model that knows the payload (Pinocchio both), and the Panda's tracking with a 2 kg
payload three ways (the bench's figures)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from nasrem.bench.adaptation import bench_adaptation
from nasrem.config import load_config
from nasrem.errors import ConfigError
from nasrem.wm.dynamics import DynamicsSupport
from nasrem.wm.payload import PayloadAdaptation, PayloadEstimator
from nasrem.wm.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
Q = np.array([0.2, -0.5, 0.3, -2.0, 0.4, 1.6, 0.7])
QD = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.6])


def _confident(robot: Robot, mass: float, com_joint: np.ndarray) -> PayloadEstimator:
    """An estimator holding this payload with a small covariance (as after a long excitation)."""
    est = PayloadEstimator(robot, estimate_inertia=False)
    est.theta[:] = [mass, *(mass * com_joint)]
    est.P[:] = np.eye(4) * 1e-4
    est.samples = 100
    return est


def test_the_adapted_terms_are_a_known_payloads() -> None:
    """A, C, g of a model with the payload folded in equal those of a model built with it (1e-9)."""
    nominal = Robot.load("panda")
    com_joint = np.array([0.01, -0.02, 0.15])
    known = Robot(pin.Model(nominal.model), nominal.description)
    j = known.model.njoints - 1
    known.model.inertias[j] = known.model.inertias[j] + pin.Inertia(2.0, com_joint, np.zeros((3, 3)))
    adapted = Robot(pin.Model(nominal.model), nominal.description)
    adaptation = PayloadAdaptation(min_updates=5, max_mass_std_kg=0.5)
    adaptation.attach(adapted.model)
    assert adaptation.offer(_confident(nominal, 2.0, com_joint))
    a, k, n = (DynamicsSupport(r) for r in (adapted, known, nominal))
    for s in (a, k, n):
        s.update(Q, QD)
    for term in ("A", "C", "g"):
        np.testing.assert_allclose(getattr(a, term), getattr(k, term), rtol=0, atol=1e-9)
    assert np.abs(a.g - n.g).max() > 1.0  # (the payload weighs: the test could fail)
    # The estimator's model stays nominal.
    np.testing.assert_array_equal(nominal.model.inertias[j].mass, Robot.load("panda").model.inertias[j].mass)


def test_an_unconfident_or_negative_estimate_is_not_taken() -> None:
    robot = Robot.load("panda")
    adaptation = PayloadAdaptation(min_updates=5, max_mass_std_kg=0.5)
    model = pin.Model(robot.model)
    adaptation.attach(model)
    early = _confident(robot, 2.0, np.zeros(3))
    early.samples = 2
    assert not adaptation.offer(early)
    wide = _confident(robot, 2.0, np.zeros(3))
    wide.P[:] = np.eye(4)  # std 1 kg
    assert not adaptation.offer(wide)
    assert adaptation.offer(_confident(robot, -0.3, np.zeros(3))) and adaptation.mass_kg == 0.0


def test_adapt_needs_the_estimate() -> None:
    with pytest.raises(ConfigError) as err:
        load_config(ROOT / "configs" / "panda_redundant.yaml", ["wm.payload.adapt=true"])
    assert err.value.key == "wm.payload.adapt"


def test_the_panda_tracks_an_unmodelled_payload_as_a_known_one_once_learned() -> None:
    """Computed torque on the Panda's sweep with 2 kg: within 1.2x of the known payload's RMS after the
    first second, at least 3x better than no payload model; the model ends carrying 2 kg."""
    a = bench_adaptation()
    assert a["adaptive_vs_known"] <= 1.2, a
    assert a["none_vs_adaptive"] >= 3.0, a
    assert a["adaptive_payload_in_model_kg"] == pytest.approx(2.0, abs=0.05)
    assert a["rms_adaptive_whole_run_rad"] < a["rms_none_whole_run_rad"] / 3
