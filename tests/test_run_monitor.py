"""The run monitor's tracking evaluation: the vectorized joint-plan path equals the per-sample one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nasrem.config import load_config
from nasrem.run import RunMonitor
from nasrem.td.planner import JointTrajectory
from nasrem.wm.robot import Robot

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_joint_plan_positions_equal_sampling_one_by_one() -> None:
    cfg = load_config(CONFIGS / "puma.yaml")
    plan = JointTrajectory(**{k: cfg["td"]["trajectory"][k] for k in ("waypoints", "segment_s", "dwell_s")})
    # before the start, across every knot, inside segments and after the end
    t = np.concatenate([[-1.0, 0.0], plan._pq.t_knots, np.random.default_rng(3).uniform(0, plan.duration_s + 1, 500)])
    got = plan.positions(t)
    for ti, row in zip(t, got, strict=True):
        plan.sample(float(ti))
        np.testing.assert_allclose(row, plan.pos, rtol=0, atol=1e-12)


def test_vectorized_evaluation_equals_the_per_sample_one() -> None:
    cfg = load_config(CONFIGS / "puma.yaml")
    robot = Robot.load(cfg["robot"])
    fast, slow = RunMonitor(cfg, robot), RunMonitor(cfg, robot)
    plan = fast.trajectory
    assert isinstance(plan, JointTrajectory)
    rng = np.random.default_rng(1)
    for k0 in range(0, 11_000, 1_000):  # polls of a run, through the whole plan and past its end
        ticks = np.arange(k0, k0 + 1_000)
        q_true = plan.positions(ticks / 1000.0) + rng.normal(0, 2e-3, (1_000, 6))
        fast._evaluate(ticks, q_true, None, None)
        slow._evaluate_per_sample(ticks, q_true, None, None)
    for name in ("joint_err", "cart_err"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.count == b.count == 11_000
        assert abs(a.max - b.max) <= 1e-12
        assert abs(a.rms() - b.rms()) <= 1e-12 and abs(a.tail_rms() - b.tail_rms()) <= 1e-12
    assert abs(fast.last_error_rad - slow.last_error_rad) <= 1e-12
