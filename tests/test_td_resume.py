"""Resuming the plan after a hold (nasrem.td.plan_clock, nasrem.td.resume_blend, the TD node).

The plan's own time stops while the executor holds and ramps back on resume; the set point starts at
the measured state and blends back onto the paused point of the path; a restarted executor continues
the plan from the time in ``td.setpoint``. The math is checked against finite differences; the node
on the real arm, SP, world-model and executor nodes stepped in this process on a real segment.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.config.sections import run_sections
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import DRIVE_BRAKING, OP_ALGORITHMS, Mode
from nasrem.runtime.node import NodeContext
from nasrem.td.plan_clock import PlanClock, smoothstep
from nasrem.td.planner import JointTrajectory, make_trajectory
from nasrem.td.resume_blend import (
    MAX_BLEND_S,
    MIN_BLEND_S,
    CartesianResumeBlend,
    JointResumeBlend,
    blend_ticks,
    ramp_ticks,
)
from nasrem.td.td_node import ServoTaskDecompositionNode
from nasrem.wm.representations import so3_exp, so3_log

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
DT = 0.001
FINE = 1e-4  # [s] a finer servo period for the finite-difference checks (their error is O(period²))


# -- the plan clock ----------------------------------------------------------------------------------
def test_smoothstep_is_the_integral_and_derivatives_it_claims() -> None:
    h = 1e-6
    for tau in (0.0, 0.1, 0.37, 0.5, 0.81, 1.0):
        _, beta, d_beta, dd_beta = smoothstep(tau)
        lo, hi = smoothstep(max(tau - h, 0.0)), smoothstep(min(tau + h, 1.0))
        span = min(tau + h, 1.0) - max(tau - h, 0.0)
        assert (hi[0] - lo[0]) / span == pytest.approx(beta, abs=1e-6)
        assert (hi[1] - lo[1]) / span == pytest.approx(d_beta, abs=1e-5)
        assert (hi[2] - lo[2]) / span == pytest.approx(dd_beta, abs=1e-4)
    assert smoothstep(1.0)[:2] == (0.5, 1.0)
    assert smoothstep(0.0) == (0.0, 0.0, 0.0, 0.0)


def test_without_holds_the_plan_time_is_the_ticks_time_bit_for_bit() -> None:
    pc = PlanClock(DT, 6)
    for k in (0, 1, 7, 1234, 99_999):
        pc.advance(k)
        assert pc.s == k * DT and pc.rate == 1.0 and pc.rate_d == pc.rate_dd == 0.0
    vel, acc, jerk = np.arange(6.0), np.arange(6.0) + 1, np.arange(6.0) + 2
    pc.scale(vel, acc, jerk)  # untouched at the run's rate
    assert vel.tolist() == list(range(6)) and acc[0] == 1.0 and jerk[0] == 2.0


@pytest.mark.parametrize("rate0", [0.0, 0.4, 1.0])
def test_the_plan_stands_while_held_and_ramps_back_continuously(rate0: float) -> None:
    pc = PlanClock(DT, 1)
    for k in range(100):
        pc.advance(k)
    s_pause = pc.s
    for _ in range(250):  # held 250 cycles
        pc.pause()
        assert pc.s == s_pause and pc.rate == 0.0
    n = 400
    pc.resume(350, n, rate0)
    s, rate = [], []
    for k in range(350, 350 + n + 50):
        pc.advance(k)
        s.append(pc.s)
        rate.append(pc.rate)
    s_a, rate_a = np.array(s), np.array(rate)
    assert s_a[0] == s_pause and rate_a[0] == pytest.approx(rate0)
    assert np.all(np.diff(s_a) >= 0) and np.all(np.diff(rate_a) >= -1e-12) and rate_a.max() <= 1.0
    # ṡ is the slope of s (central differences), and s runs at the tick rate after the ramp
    assert np.allclose(np.gradient(s_a, DT)[1:-1], rate_a[1:-1], atol=2e-5)  # O(dt² s⃛)
    assert np.diff(s_a[n + 1 :]) == pytest.approx(DT, abs=1e-15)
    # delayed by the hold (250 ticks) plus the speed the ramp missed: (1 - rate0) n/2 ticks
    lag = (350 + n + 49) * DT - s_a[-1]
    assert lag == pytest.approx((250 + 1) * DT + (1 - rate0) * n / 2 * DT, abs=1e-12)


def test_time_scaling_is_the_chain_rule_of_the_plan() -> None:
    """ż_d, z̈_d, z⃛_d of the time-scaled plan against finite differences of z(s(t))."""
    traj = JointTrajectory([[0.0, 0.5], [1.0, -0.5], [0.2, 0.3]], [1.0], dwell_s=0.1)
    pc = PlanClock(FINE, 2)
    pc.advance(6000)
    pc.pause()
    pc.resume(10_000, 5000, 0.2)

    def at(k: int) -> tuple[np.ndarray, ...]:
        pc.advance(k)
        traj.sample(pc.s)
        out = traj.pos.copy(), traj.vel.copy(), traj.acc.copy(), traj.jerk.copy()
        pc.scale(*out[1:])
        return out

    for k in (10_030, 11_500, 12_500, 14_200):
        _, v0, a0, j0 = at(k)
        pm, vm, am, _ = at(k - 1)
        pp, vp, ap, _ = at(k + 1)
        assert np.allclose((pp - pm) / (2 * FINE), v0, rtol=1e-6, atol=1e-7)
        assert np.allclose((vp - vm) / (2 * FINE), a0, rtol=1e-5, atol=1e-5)
        assert np.allclose((ap - am) / (2 * FINE), j0, rtol=1e-4, atol=1e-3)


# -- the blends --------------------------------------------------------------------------------------
def test_joint_blend_starts_at_the_measured_state_and_fades_to_zero() -> None:
    b = JointResumeBlend(3)
    off, rate = np.array([0.05, -0.02, 0.0]), np.array([0.3, 0.0, -0.1])
    b.start(10, off, rate, 2000, FINE)
    z = [np.zeros(3) for _ in range(4)]
    b.apply(10, *z)
    assert np.allclose(z[0], off) and np.allclose(z[1], rate) and np.allclose(z[2], 0.0)
    hist = []
    for k in range(10, 2010):
        z = [np.zeros(3) for _ in range(4)]
        b.apply(k, *z)
        hist.append(z)
    pos, vel, acc, jerk = (np.array([h[i] for h in hist]) for i in range(4))
    assert np.allclose(np.gradient(pos, FINE, axis=0)[1:-1], vel[1:-1], atol=1e-5)
    assert np.allclose(np.gradient(vel, FINE, axis=0)[1:-1], acc[1:-1], atol=1e-3)
    assert np.allclose(np.gradient(acc, FINE, axis=0)[1:-1], jerk[1:-1], atol=1e-1)
    assert np.abs(pos[-1]).max() < 1e-9 and np.abs(vel[-1]).max() < 1e-5 and b.active
    z = [np.ones(3) for _ in range(4)]
    b.apply(2010, *z)  # past the end: nothing added, and the blend ends
    assert not b.active and all(np.all(v == 1.0) for v in z)


def _rot(k: np.ndarray, th: float) -> np.ndarray:
    return so3_exp(k * th)


def test_cartesian_blend_angular_rates_are_those_of_the_blended_pose() -> None:
    """ω_d, ω̇_d, ω⃛_d of R_d = Rot(k, θ(t)) R_plan(t) against finite differences of R_d, for a plan
    turning about another axis (so the cross terms matter)."""
    axis_p = np.array([0.0, 0.6, 0.8])
    w_p = 0.7  # plan: R_plan(t) = Rot(axis_p, w_p t + c t²) R0, ω = axis_p (w_p + 2 c t)
    c = 0.9
    R0 = _rot(np.array([1.0, 0.0, 0.0]), 0.4)
    k = np.array([1.0, 2.0, -2.0]) / 3.0
    b = CartesianResumeBlend()
    b.start(0, np.array([0.01, 0.0, -0.02]), np.array([0.05, 0.0, 0.0]), k, 0.3, -0.4, 3000, FINE)

    def pose(i: int) -> tuple[np.ndarray, ...]:
        t = i * FINE
        T = np.eye(4)
        T[:3, :3] = _rot(axis_p, w_p * t + c * t * t) @ R0
        twist = np.concatenate([[0.1, 0.0, 0.0], axis_p * (w_p + 2 * c * t)])
        accel = np.concatenate([[0.0, 0.0, 0.0], axis_p * 2 * c])
        jerk = np.zeros(6)
        b.active = True
        b.apply(i, T, twist, accel, jerk)
        return T, twist, accel, jerk

    T0, tw0, _, _ = pose(0)
    assert np.allclose(so3_log(T0[:3, :3] @ (_rot(axis_p, 0.0) @ R0).T), k * 0.3)
    assert np.allclose(tw0[3:], _rot(k, 0.3) @ (axis_p * w_p) + (-0.4) * k)  # ω_d(0) = Rot ω_plan + k θ̇0
    for i in (50, 600, 1500, 2400):
        Tm, twm, acm, _ = pose(i - 1)
        _, twi, aci, jei = pose(i)
        Tp, twp, acp, _ = pose(i + 1)
        w_fd = so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * FINE)
        assert np.allclose(w_fd, twi[3:], atol=1e-6)
        assert np.allclose((twp - twm) / (2 * FINE), aci, atol=1e-5)
        assert np.allclose((acp - acm) / (2 * FINE), jei, atol=1e-3)


def test_blend_and_ramp_are_sized_by_the_plans_peak_rates() -> None:
    v, a = np.array([1.0, 0.5]), np.array([2.0, 2.0])
    assert blend_ticks(np.zeros(2), v, a, 0.0, DT) == round(MIN_BLEND_S / DT)
    n = blend_ticks(np.array([0.5, 0.0]), v, a, 0.0, DT)
    assert 1.875 * 0.5 / (n * DT) <= 0.5 * v[0] + 1e-9  # the blend's peak speed within half the plan's
    # The arm still moving at 60 % of the plan's speed: the plan takes up to 80 %, the blend 20 %.
    m = blend_ticks(np.array([0.1, 0.0]), v, a, 0.6, DT)
    assert 1.875 * 0.1 / (m * DT) <= 0.2 * v[0] + 1e-9
    assert blend_ticks(np.array([0.1, 0.0]), v, a, 1.0, DT) == round(MAX_BLEND_S / DT)
    assert ramp_ticks(np.zeros(2), a, 0.0, n, DT) == 2 * n
    m = ramp_ticks(np.array([1.0, 0.0]), np.array([0.1, 1.0]), 0.0, n, DT)
    assert 1.875 * 1.0 / (m * DT) <= 0.1 + 1e-9  # the ramp's s̈ z' within the plan's peak acceleration
    assert ramp_ticks(np.array([1.0, 0.0]), np.array([0.1, 1.0]), 1.0, n, DT) == 2 * n


# -- the TD node, in process -------------------------------------------------------------------------
def _executor(ns: InProcessNodeSet) -> tuple[int, ServoTaskDecompositionNode]:
    i = next(i for i, (s, _, _) in enumerate(ns.nodes) if s.name == "executor")
    node = ns.nodes[i][1]
    assert isinstance(node, ServoTaskDecompositionNode)
    return i, node


class _Trace:
    """Per tick: the executor's mode, set point, plan time and rate; the arm's true state."""

    def __init__(self, ns: InProcessNodeSet) -> None:
        self.ns = ns
        self.hw = ns.gds.reader("hw.sensors")
        self.sp = ns.gds.reader("td.setpoint")
        self.h, self.s = self.hw.new_value(), self.sp.new_value()
        self.rows: list[dict[str, Any]] = []

    def step(self, k: int, skip: set[str] | None = None) -> dict[str, Any]:
        names = {s.name for s, _, _ in self.ns.nodes}
        self.ns.step(k, only=None if not skip else names - skip)
        _, ex = _executor(self.ns)
        self.hw.read(self.h)
        self.sp.read(self.s)
        x = ex.inputs
        row = {
            "tick": k,
            "mode": int(ex.executor.mode),
            "q_d": x.q_d.copy(),
            "qd_d": x.qd_d.copy(),
            "q": x.q.copy(),
            "q_true": self.h["q_true"].copy(),
            "qd_true": self.h["qd_true"].copy(),
            "plan_time_s": float(self.s["plan_time_s"]),
            "plan_rate": float(self.s["plan_rate"]),
            "sp_tick": int(self.s["tick"]),
        }
        self.rows.append(row)
        return row

    def col(self, key: str, lo: int = 0, hi: int | None = None) -> np.ndarray:
        return np.array([r[key] for r in self.rows[lo:hi]])


def _lockstep(config: str) -> dict[str, Any]:
    cfg = load_config(CONFIGS / config)
    cfg["clock"] = "lockstep"
    return cfg


HOLD_AT = 1625  # mid-segment of configs/puma.yaml: the arm moves at up to 1.7 rad/s
HOLD_TICKS = 1000


def _hold_on_late_kinematics(ns: InProcessNodeSet) -> None:
    """Make the executor hold on late kinematics (leaving the kinematics node out of a tick makes it hold
    after 3 ticks) although configs/puma.yaml's joint-space computed torque does not use them: these
    tests are about the resume after a hold, whatever its cause, and the dynamics support keeps running
    through it as it did in the runs the bounds come from."""
    _, ex = _executor(ns)
    ex.needs_kinematics = True


def test_after_a_hold_the_plan_continues_from_where_it_paused_at_the_plans_speed() -> None:
    cfg = _lockstep("puma.yaml")
    plan = make_trajectory(run_sections(cfg).td.trajectory)
    assert isinstance(plan, JointTrajectory)
    with InProcessNodeSet(cfg, "lockstep") as ns:
        _hold_on_late_kinematics(ns)
        tr = _Trace(ns)
        for k in range(HOLD_AT + HOLD_TICKS + 3000):
            tr.step(k, {"kinematics"} if HOLD_AT <= k < HOLD_AT + HOLD_TICKS else None)
        _, ex = _executor(ns)
        saturation = ex.executor.saturation_cycles
    mode = tr.col("mode")
    held = np.flatnonzero(mode == Mode.HOLD)
    assert len(held) >= HOLD_TICKS - 5 and held[-1] == len(held) + held[0] - 1  # one hold, no other
    first, resume = int(held[0]), int(held[-1]) + 1
    t_plan = tr.col("plan_time_s")
    # The plan stood still through the hold at the time of the last running cycle ...
    assert np.all(t_plan[first:resume] == t_plan[first - 1]) and np.all(tr.col("plan_rate", first, resume) == 0.0)
    assert np.all(tr.col("qd_d", first, resume) == 0.0)
    # ... and went on from there: from the point of the path nearest where the arm coasted to (ahead of
    # the paused one, not further than the plan would have gone), with the set point at the measured
    # state (no step in the error).
    assert t_plan[first - 1] < t_plan[resume] <= t_plan[first - 1] + (resume - first + 1) * DT
    assert np.allclose(tr.rows[resume]["q_d"], tr.rows[resume]["q"], atol=1e-12)
    plan.sample(t_plan[first - 1])
    behind = np.abs(tr.rows[resume]["q"] - plan.pos).max()
    plan.sample(t_plan[resume])
    assert np.abs(tr.rows[resume]["q"] - plan.pos).max() < 0.5 * behind
    # The commanded speed after the resume is within the plan's own peak speed, per joint, and the
    # arm follows it (before the change: driven back ~2 rad at saturated torque).
    v_plan = plan.peak_rates()[0]
    assert np.all(np.abs(tr.col("qd_d", resume)).max(axis=0) <= v_plan + 1e-9)
    assert np.all(np.abs(tr.col("qd_true", resume)).max(axis=0) <= 1.05 * v_plan)
    assert saturation == 0
    err = np.abs(tr.col("q_d", resume) - tr.col("q_true", resume)).max(axis=1)
    before = np.abs(tr.col("q_d", 0, first) - tr.col("q_true", 0, first)).max()
    # The blend back onto the path peaks 70 ms after the resume: 2.56 mrad measured (1.99 while lockstep
    # gave the executor the dynamics and kinematics of the very tick they were computed at, not one
    # tick later as in real time); a bad resume was ~2 rad off
    assert err.max() <= max(4 * before, 3e-3), (err.max(), before)
    # The path is then continued, late by the hold and half the ramp: the plan's time runs at the run's
    # rate again, and the set point is the plan's at that time.
    assert np.diff(t_plan[-500:]) == pytest.approx(DT, abs=1e-12)
    lag = tr.rows[-1]["sp_tick"] * DT - t_plan[-1]
    assert HOLD_TICKS * DT - 0.01 <= lag <= HOLD_TICKS * DT + 2.0, lag
    plan.sample(t_plan[-1])
    assert np.allclose(tr.rows[-1]["q_d"], plan.pos, atol=1e-12)


def test_a_short_hold_costs_no_slowdown() -> None:
    """A hold of two cycles (the kinematics 5 ticks late): the arm still moves at the plan's speed, so
    the plan resumes where the arm is along the path at its full rate, hardly late at all."""
    cfg = _lockstep("puma.yaml")
    with InProcessNodeSet(cfg, "lockstep") as ns:
        _hold_on_late_kinematics(ns)
        tr = _Trace(ns)
        for k in range(HOLD_AT + 1000):
            tr.step(k, {"kinematics"} if HOLD_AT <= k < HOLD_AT + 5 else None)
    held = np.flatnonzero(tr.col("mode") == Mode.HOLD)
    assert 1 <= len(held) <= 3
    resume = int(held[-1]) + 1
    assert tr.rows[resume]["plan_rate"] > 0.95
    lag = tr.rows[-1]["sp_tick"] * DT - tr.rows[-1]["plan_time_s"]
    assert lag <= 3 * DT, lag


def test_a_restarted_executor_continues_the_plan_from_its_record() -> None:
    """The executor is killed (not stepped for 400 ticks) and a new instance configured on the same
    segment, as the supervisor's restart does: it continues the plan at the time its predecessor
    published, from the measured state, instead of at the run's tick."""
    cfg = _lockstep("puma.yaml")
    kill_at, dead = 1400, 400
    with InProcessNodeSet(cfg, "lockstep") as ns:
        tr = _Trace(ns)
        for k in range(kill_at):
            tr.step(k)
        s_killed = tr.rows[-1]["plan_time_s"]
        assert s_killed == (kill_at - 1) * DT  # no hold so far: the plan's time is the run's
        for k in range(kill_at, kill_at + dead):
            tr.step(k, {"executor"})
        i, old = _executor(ns)
        spec, _, clock = ns.nodes[i]
        g = GlobalDataSystem.attach(ns.gds.name, ns.layout, "executor")  # the new process's attachment
        ns.handles.append(g)
        new = ServoTaskDecompositionNode()
        new.name = "executor"
        new.configure(NodeContext(spec.name, g, spec.config, spec.schedule, clock, restarts=1, ports=spec.ports))
        assert new.plan_clock.paused and new.plan_clock.s == s_killed
        assert tr.sp.read(tr.s).seq and float(tr.s["plan_time_s"]) == s_killed  # published again as it was
        ns.nodes[i] = (spec, new, clock)
        first = tr.step(kill_at + dead)
        for k in range(kill_at + dead + 1, kill_at + dead + 3000):
            tr.step(k)
    # The new instance goes on from its predecessor's plan time (or from the point of the path nearest
    # the arm ahead of it, where the arm rolled on while braked), from the measured state: no jump to
    # where the run's clock is, 0.4 s further along a path moving at up to 1.7 rad/s.
    assert first["mode"] == Mode.RUNNING
    assert s_killed <= first["plan_time_s"] <= s_killed + 0.5 * dead * DT, first["plan_time_s"]
    assert np.allclose(first["q_d"], first["q"], atol=1e-12)
    t_plan = tr.col("plan_time_s", kill_at + dead)
    assert np.all(np.diff(t_plan) > 0)
    lag = tr.rows[-1]["sp_tick"] * DT - t_plan[-1]
    assert lag >= 0.5 * dead * DT
    # The commanded speed stays within the plan's (the arm, braked, was nearly at rest at the restart).
    plan = make_trajectory(run_sections(cfg).td.trajectory)
    assert isinstance(plan, JointTrajectory)
    assert np.all(np.abs(tr.col("qd_d", kill_at + dead + 1)).max(axis=0) <= plan.peak_rates()[0] + 1e-9)
    assert old is not new


def test_teleoperation_set_point_is_the_operators_after_a_hold() -> None:
    """The operator's set point is not a plan: after a hold the executor tracks it as it is (no blend,
    no pause of the operator's motion)."""
    cfg = _lockstep("puma_teleop.yaml")
    assert cfg["operator"]["algorithm"] == "teleoperation"
    with InProcessNodeSet(cfg, "lockstep") as ns:
        op = ns.gds.reader("op.setpoint")
        o = op.new_value()
        _, ex = _executor(ns)
        names = {s.name for s, _, _ in ns.nodes}
        held = 0
        for k in range(2500):
            ns.step(k, only=names - {"kinematics"} if 1500 <= k < 1800 else None)
            op.read(o)
            held += ex.executor.mode == Mode.HOLD
            if k >= 1800 and ex.executor.mode == Mode.RUNNING and bool(o["active"]):
                assert ex.jobs.op_algorithm == OP_ALGORITHMS["teleoperation"]
                assert np.allclose(ex.inputs.T_d, o["T_0"], atol=1e-12)
                assert np.allclose(ex.inputs.xd_d, o["xd_0"], atol=1e-12)
    assert held >= 290


@pytest.mark.parametrize(("kv", "clean"), [(None, True), ([20.0] * 7, False)], ids=["config", "uniform-20"])
def test_panda_hold_and_resume_stay_within_the_wrist_torque_limits(kv: list[float] | None, clean: bool) -> None:
    """configs/panda_redundant.yaml holds with less damping on the light wrist joints: a hold at speed
    and the resume saturate no joint and SP rejects no reading. The uniform default (20 N m s/rad on
    every joint) demands more than the wrist's 12 N m: the check fails without the config's gains."""
    cfg = _lockstep("panda_redundant.yaml")
    if kv is not None:
        cfg["td"]["hold"]["kv"] = kv
    with InProcessNodeSet(cfg, "lockstep") as ns:
        js = ns.gds.reader("sp.joint_state")
        v = js.new_value()
        rejected = 0
        for k in range(4500):  # hold over 1.6..2.1 s: the arm moves fastest mid-segment
            ns.step(k, only={s.name for s, _, _ in ns.nodes} - {"kinematics"} if 1600 <= k < 2100 else None)
            js.read(v)
            rejected += int(not v["valid"].all())
        _, ex = _executor(ns)
        saturated = ex.executor.saturation_cycles
    assert (saturated == 0 and rejected == 0) == clean, (saturated, rejected)


def test_after_the_arm_braked_for_a_stalled_executor_the_plan_goes_on_from_the_arm() -> None:
    """The executor gets no cycle for 300 ticks (the chain stalled: the arm's watchdog brakes after 20),
    then runs again: the plan goes on as after a hold, from the measured state within the plan's peak
    speed, instead of jumping 300 ms ahead and driving the braked arm back at the torque limit."""
    cfg = _lockstep("puma.yaml")
    plan = make_trajectory(run_sections(cfg).td.trajectory)
    assert isinstance(plan, JointTrajectory)
    stall = range(HOLD_AT, HOLD_AT + 300)
    with InProcessNodeSet(cfg, "lockstep") as ns:
        tr = _Trace(ns)
        hw = ns.gds.reader("hw.sensors")
        h = hw.new_value()
        braked = 0
        for k in range(HOLD_AT + 2500):
            tr.step(k, {"executor"} if k in stall else None)
            hw.read(h)
            braked += int(h["drive_state"]) == DRIVE_BRAKING
        _, ex = _executor(ns)
        saturation = ex.executor.saturation_cycles
    assert braked >= len(stall) - cfg["plant"]["command_timeout_cycles"] - 1
    back = stall.stop  # the executor's first cycle after the stall
    t_plan = tr.col("plan_time_s")
    last = t_plan[stall.start - 1]
    assert last < t_plan[back] <= last + (len(stall) + 1) * DT
    assert np.allclose(tr.rows[back]["q_d"], tr.rows[back]["q"], atol=1e-12)  # from the measured state
    v_plan = plan.peak_rates()[0]
    assert np.all(np.abs(tr.col("qd_d", back)).max(axis=0) <= v_plan + 1e-9)
    assert np.all(np.abs(tr.col("qd_true", back)).max(axis=0) <= 1.05 * v_plan)
    assert saturation == 0
