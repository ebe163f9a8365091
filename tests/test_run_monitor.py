"""The run monitor's tracking evaluation: the vectorized joint-plan path equals the per-sample one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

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


def _per_sample_reference(mon: RunMonitor, ticks: np.ndarray, q_true: np.ndarray, q_ref: np.ndarray | None) -> None:
    """The monitor's evaluation of a joint-space reference one sample at a time (its previous code)."""
    plan = mon.trajectory
    assert isinstance(plan, JointTrajectory)
    err, cart = np.empty(len(ticks)), np.empty(len(ticks))
    for i in range(len(ticks)):
        T_true = mon.kin_true.update_pose(q_true[i])
        if q_ref is None:
            plan.sample(int(ticks[i]) / mon.rate_hz)
            qr = plan.pos
        else:
            qr = q_ref[i]
        err[i] = np.abs(qr - q_true[i]).max()
        cart[i] = np.linalg.norm(mon.kin_des.update_pose(qr)[:3, 3] - T_true[:3, 3])
    mon.joint_err.add(ticks, err)
    mon.last_error_rad = float(err[-1])
    mon.cart_err.add(ticks, cart)


@pytest.mark.parametrize("operator", [False, True], ids=["plan", "operator-set-point"])
def test_vectorized_evaluation_equals_the_per_sample_one(operator: bool) -> None:
    cfg = load_config(CONFIGS / "puma.yaml")
    robot = Robot.load(cfg["robot"])
    fast, slow = RunMonitor(cfg, robot), RunMonitor(cfg, robot)
    plan = fast.trajectory
    assert isinstance(plan, JointTrajectory)
    rng = np.random.default_rng(1)
    for k0 in range(0, 11_000, 1_000):  # polls of a run, through the whole plan and past its end
        ticks = np.arange(k0, k0 + 1_000)
        q_plan = plan.positions(ticks / 1000.0)
        q_true = q_plan + rng.normal(0, 2e-3, (1_000, 6))
        # the reference: the plan, or (operator modes) the commanded joint set point of each sample
        q_ref = q_plan + rng.normal(0, 1e-3, (1_000, 6)) if operator else None
        fast._evaluate(ticks, q_true, q_ref, None)
        _per_sample_reference(slow, ticks, q_true, q_ref)
    for name in ("joint_err", "cart_err"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.count == b.count == 11_000
        assert abs(a.max - b.max) <= 1e-12
        assert abs(a.rms() - b.rms()) <= 1e-12 and abs(a.tail_rms() - b.tail_rms()) <= 1e-12
    assert abs(fast.last_error_rad - slow.last_error_rad) <= 1e-12


def _servo_chunk(ticks: np.ndarray, modes: list[int], reasons: list[int], overload: int = 0) -> np.ndarray:
    from nasrem.interfaces.records import record_dtypes

    s = np.zeros(len(ticks), dtype=record_dtypes(6)["hist.servo"])
    s["tick"] = s["src_tick"] = ticks
    s["mode"], s["hold_reason"], s["overload"] = modes, reasons, overload
    return s


def test_a_hold_that_starts_at_the_first_sample_of_a_read_is_an_event() -> None:
    """The monitor compares each sample with the one before, across reads (a hold that began exactly at
    a read's first sample and lasted to its end was missed when the first was compared with the last)."""
    from nasrem.interfaces.vocabulary import OVERLOAD_MISS_RATE, HoldReason, Mode

    cfg = load_config(CONFIGS / "puma.yaml")
    mon = RunMonitor(cfg, Robot.load(cfg["robot"]))
    run, hold = int(Mode.RUNNING), int(Mode.HOLD)
    mon._on_servo(_servo_chunk(np.arange(0, 10), [run] * 10, [0] * 10))
    mon._on_servo(_servo_chunk(np.arange(10, 20), [hold] * 10, [int(HoldReason.STOPPED)] * 10))
    assert [(e["tick"], e["event"], e["reason"]) for e in mon.events] == [(10, "hold", "stopped")]
    assert mon.stopped_tick == 10
    over = int(HoldReason.OVERLOAD)
    mon._on_servo(_servo_chunk(np.arange(20, 30), [run] * 5 + [hold] * 5, [0] * 5 + [over] * 5, OVERLOAD_MISS_RATE))
    assert mon.events[-2]["event"] == "resume" and mon.events[-1]["exceeded"] == ["miss_rate"]
    assert mon.overload_events == 1 and mon.overload_now == OVERLOAD_MISS_RATE


def test_the_status_line_says_overload_while_it_lasts_and_each_stop_as_it_happens() -> None:
    """StatusLine on a monitor fed by hand: OVERLOAD with the causes while the newest sample carries
    them (before the goals), then ok; the hold and a stop request said once each."""
    import io

    from nasrem.interfaces.vocabulary import OVERLOAD_CONSECUTIVE, HoldReason, Mode
    from nasrem.run.status import StatusLine
    from nasrem.runtime.supervisor import Health

    cfg = load_config(CONFIGS / "puma.yaml")
    mon = RunMonitor(cfg, Robot.load(cfg["robot"]))
    mon.drain = lambda: None  # type: ignore[method-assign]  # no segment: the test feeds the monitor
    out = io.StringIO()
    status = StatusLine(mon, 0.0, stream=out)
    hold, over = int(Mode.HOLD), int(HoldReason.OVERLOAD)
    mon._on_servo(_servo_chunk(np.arange(0, 10), [hold] * 10, [over] * 10, OVERLOAD_CONSECUTIVE))
    mon.events.append({"tick": 10, "t_s": 0.01, "source": "supervisor", "event": "stop", "reason": "nasrem stop",
                       "kind": "controlled"})  # fmt: skip
    status(Health(0.0, "RUNNING"))
    text = out.getvalue()
    assert "executor HOLD (overload: consecutive_misses exceeded)" in text
    assert "STOP asked by nasrem stop: decelerating along the path, then hold" in text
    assert text.strip().endswith("OVERLOAD: consecutive_misses (holding)")
    mon._on_servo(_servo_chunk(np.arange(10, 20), [int(Mode.RUNNING)] * 10, [0] * 10))
    status(Health(0.0, "RUNNING"))
    assert out.getvalue().strip().endswith("ok") and out.getvalue().count("executor HOLD") == 1
