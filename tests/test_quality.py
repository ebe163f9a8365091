"""The node set's quality bars (issue: the node set), measured on the real multi-process system in
lockstep: the same processes and shared memory as a real-time run, deterministic and unloaded by the
machine's timing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from nasrem.config import load_config
from nasrem.run import run, run_duration_s

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def lockstep(config: str, overrides: list[str] | None = None) -> dict[str, Any]:
    cfg = load_config(CONFIGS / config, overrides)
    cfg["clock"] = "lockstep"
    s = run(cfg, run_duration_s(cfg, None), quiet=True)
    assert s["exit_code"] == 0, s["stop_reason"]
    assert s["samples_lost"] == {"hist.hw": 0, "hist.servo": 0}
    return s


@pytest.fixture(scope="module")
def puma() -> dict[str, Any]:
    return lockstep("puma.yaml")


@pytest.mark.slow
def test_puma_computed_torque_tracks_within_the_bars(puma: dict[str, Any]) -> None:
    tr = puma["tracking"]
    assert tr["rms_joint_error_rad"] <= 1e-3, tr
    assert tr["max_joint_error_rad"] <= 5e-3, tr
    assert max(tr["peak_joint_speed_rad_s"]) >= 1.0  # the demo moves: at least 1 rad/s
    assert puma["safety"]["saturation_cycles"] == 0 and puma["safety"]["hold_cycles"] == 0
    assert puma["safety"]["torque_limit_violations"] == 0
    assert puma["servo_cycles"] == 10001


@pytest.mark.slow
def test_dynamics_every_16_ms_is_within_10_percent_of_every_1_ms() -> None:
    """§4.2: "by updating the dynamic model every 10-16 milliseconds, World Modeling can supply Servo
    Task Decomposition with sufficiently accurate values"."""
    slow = lockstep("puma.yaml", ["wm.dynamics.period_s=0.016"])["tracking"]["rms_joint_error_rad"]
    fast = lockstep("puma.yaml", ["wm.dynamics.period_s=0.001"])["tracking"]["rms_joint_error_rad"]
    assert slow <= 1.10 * fast, (slow, fast)


@pytest.mark.slow
def test_plain_pd_is_at_least_3x_worse_than_computed_torque(puma: dict[str, Any]) -> None:
    pd = lockstep("puma.yaml", ["td.servo_algorithm=pd", "goals.max_joint_error_rad=0.02"])["tracking"][
        "rms_joint_error_rad"
    ]
    assert pd >= 3.0 * puma["tracking"]["rms_joint_error_rad"], (pd, puma["tracking"])


@pytest.mark.slow
def test_panda_path_near_a_singularity_stays_smooth() -> None:
    s = lockstep("panda_redundant.yaml")
    assert s["safety"]["saturation_cycles"] == 0 and s["safety"]["hold_cycles"] == 0
    assert max(s["tracking"]["peak_joint_speed_rad_s"]) < 2.0  # [rad/s] bounded rates near the singularity
    assert s["tracking"]["max_cartesian_error_m"] < 5e-3


@pytest.mark.slow
def test_puma_cartesian_config_tracks_its_path() -> None:
    """Operational-space control in C_z = world on a Cartesian path: the tool within 0.5 mm RMS, 2 mm max."""
    s = lockstep("puma_cartesian.yaml")
    assert s["servo_algorithm"] == "operational_space"
    assert s["tracking"]["rms_cartesian_error_m"] <= 0.5e-3, s["tracking"]
    assert s["tracking"]["max_cartesian_error_m"] <= 2e-3, s["tracking"]
    assert s["safety"]["saturation_cycles"] == 0 and s["safety"]["hold_cycles"] == 0


@pytest.mark.slow
def test_obstacle_avoidance_keeps_the_links_at_least_rho0_over_2_away() -> None:
    cfg = load_config(CONFIGS / "puma_avoid.yaml")
    rho0 = cfg["obstacles"][0]["rho0"]
    with_avoidance = lockstep("puma_avoid.yaml")
    assert with_avoidance["obstacles"]["min_clearance_m"] >= rho0 / 2, with_avoidance["obstacles"]
    assert with_avoidance["safety"]["saturation_cycles"] == 0
    # The same run without the sphere reaching Level 2's avoidance (η → 0): the forearm hits it.
    without = lockstep(
        "puma_avoid.yaml", ["obstacles=[{center: [0.645, -0.15, 0.77], radius: 0.08, eta: 1.0e-12, rho0: 0.15}]"]
    )
    assert without["obstacles"]["min_clearance_m"] < 0.0, without["obstacles"]
