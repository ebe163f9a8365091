"""A starved servo chain (the overload issue): the deterministic reproduction of its divergence.

A run on a loaded machine diverged (joint error 13.6 rad with every status line ``ok``): its processes
missed their cycles. Here the run's real nodes are stepped in this process (lockstep,
:class:`~nasrem.inprocess.InProcessNodeSet`), the arm at every tick and the others left out of a
seeded random 45 % of the ticks, as a starved run leaves them (the arm samples on; the nodes take the
newest sample when they run again). The cause was SP's filter: it applied the gain designed for one
period over a gap of several (``tests/test_sp_reference.py`` has the filter's own checks).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.config.sections import run_sections
from nasrem.gds.views import LatestValue
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import (
    OVERLOAD_CONSECUTIVE,
    OVERLOAD_MISS_RATE,
    OVERLOAD_STATE_AGE,
    HoldReason,
    Mode,
)
from nasrem.td.overload import OverloadLimits, OverloadSupervisor, law_delay_margin_s, state_age_limit_s
from nasrem.td.td_node import ServoTaskDecompositionNode
from nasrem.td.torque_gains import torque_gains
from nasrem.wm.control import pd_delay_margin_s

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _lockstep(config: str) -> dict[str, Any]:
    cfg = load_config(CONFIGS / config)
    cfg["clock"] = "lockstep"
    return cfg


def starved_run(cfg: dict[str, Any], starved: tuple[str, ...], p: float, ticks: int, seed: int = 1) -> dict[str, float]:
    """Step ``ticks`` ticks, each node of ``starved`` left out of a tick with probability ``p``; the max
    joint error |θ_d - θ_true| and the executor's saturated cycles."""
    rng = np.random.default_rng(seed)
    rows = _trace(cfg, lambda k: {n for n in starved if rng.random() < p}, ticks)
    return {
        "max_error_rad": max(r["err"] for r in rows),
        "saturated": rows[-1]["saturated"],
        "sp_rejections": rows[-1]["sp_rejections"],
    }


@pytest.mark.parametrize(
    "starved",
    [("sp",), ("executor",), ("sp", "executor", "kinematics", "dynamics")],
    ids=["sp", "executor", "every-node"],
)
def test_a_starved_chain_stays_on_its_path(starved: tuple[str, ...]) -> None:
    """configs/puma.yaml's first 2 s (the arm at up to 1.7 rad/s), 45 % of the cycles of the starved
    nodes missed: max joint error below 0.03 rad (measured 10-17 mrad; it was 2-5 rad when SP starved,
    with 250 saturated cycles in the first 0.5 s), no saturated demand, and SP rejects no reading (the
    readings are good: a misprediction over the gaps showed as rejections, then HOLD sensor_fault)."""
    cfg = _lockstep("puma.yaml")
    cfg["servo"]["overload"]["enabled"] = False  # the cause's fix alone, without the supervisor's holds
    result = starved_run(cfg, starved, 0.45, 2000)
    assert result["max_error_rad"] < 0.03 and result["saturated"] == 0 and result["sp_rejections"] == 0, result


# ---- the delay margin of the control laws ------------------------------------------------------------
def _delayed_pd_grows(kp: float, kv: float, delay_s: float, t_end: float = 3.0, h: float = 1e-5) -> bool:
    """Simulate ë = -(kp e + kv ė)(t - delay) from e = 1e-3 (semi-implicit Euler, step h): whether |e|
    at the end is larger than at the start."""
    n_delay = round(delay_s / h)
    e, ed = 1e-3, 0.0
    hist_e, hist_ed = [e] * (n_delay + 1), [ed] * (n_delay + 1)
    for k in range(round(t_end / h)):
        i = k % (n_delay + 1)  # the oldest entry of the ring: the state delay_s ago
        u = -(kp * hist_e[i] + kv * hist_ed[i])
        ed += h * u
        e += h * ed
        hist_e[i], hist_ed[i] = e, ed
    return abs(e) > 1e-3


@pytest.mark.parametrize(("kp", "kv"), [(400.0, 40.0), (900.0, 60.0), (100.0, 5.0)])
def test_the_pd_delay_margin_is_where_the_delayed_loop_goes_unstable(kp: float, kv: float) -> None:
    """The closed form (phase margin over crossover) against a simulation of the delayed loop: stable at
    0.9 of the margin, growing at 1.1 of it."""
    tau = pd_delay_margin_s(kp, kv)
    assert not _delayed_pd_grows(kp, kv, 0.9 * tau)
    assert _delayed_pd_grows(kp, kv, 1.1 * tau)


def test_the_demo_laws_margins_and_the_state_age_limit_they_give() -> None:
    """computed torque at kp 400, kv 40 (the PUMA demo): 32 ms, so a state up to 8 ms old may be used; a
    torque-gain law's margin scales with the joint's inertia (a 4x heavier joint, half the gains' rate)."""
    cfg = _lockstep("puma.yaml")
    run = run_sections(cfg)
    gains = run.td.gains
    margin = law_delay_margin_s("computed_torque", gains, np.ones(6))
    assert margin == pytest.approx(0.0323, abs=5e-4)
    assert state_age_limit_s(run.servo.overload, margin, 0.001) == pytest.approx(margin / 4)
    light, heavy = (law_delay_margin_s("pd", torque_gains(gains, np.full(6, m)), np.full(6, m)) for m in (1.0, 4.0))
    assert heavy > light
    short = dataclasses.replace(run.servo.overload, max_state_age_s=0.0005)
    assert state_age_limit_s(short, margin, 0.001) == 0.002  # never below 2 periods


# ---- the supervisor on hand-made sample streams ----------------------------------------------------
def _limits(**kw: Any) -> OverloadLimits:
    base = {
        "period_ns": 1_000_000,
        "window": 100,
        "max_misses": 5,
        "max_consecutive": 10,
        "max_state_age_ns": 8_000_000,
        "settle": 50,
    }
    base.update(kw)
    return OverloadLimits(**base)


def _feed(sup: OverloadSupervisor, samples: Any, latency_ns: int = 300_000) -> list[int]:
    return [sup.commanded(k, latency_ns) for k in samples]


def test_the_supervisor_trips_on_the_windows_miss_rate_and_resumes_after_settling() -> None:
    sup = OverloadSupervisor(_limits())
    assert _feed(sup, range(200)) == [0] * 200
    # 6 samples without a command within 100: above 5 → trips at the sixth
    got = _feed(sup, [201, 203, 205, 207, 209, 211])
    assert got[:5] == [0] * 5 and got[5] == OVERLOAD_MISS_RATE and sup.trips == 1
    # healthy again: the misses leave the window (100 samples), then 50 samples with at most half the
    # limit (2) in the window
    causes = _feed(sup, range(212, 400))
    cleared_at = 212 + causes.index(0)
    # the missed samples were 200, 202, ..., 210; the window holds <= 2 of them from sample 306 on
    # (206's slot is reused by 306), and 50 such samples later the hold clears
    assert cleared_at == 306 + 50 - 1, cleared_at
    assert sup.trips == 1


def test_a_late_command_is_a_miss_and_an_isolated_one_does_not_restart_the_settling() -> None:
    sup = OverloadSupervisor(_limits())
    _feed(sup, range(100))
    assert _feed(sup, range(100, 106), latency_ns=2_500_000)[-1] == OVERLOAD_MISS_RATE  # two periods late
    settle = _feed(sup, range(106, 300))
    first_ok = settle.index(0)
    sup2 = OverloadSupervisor(_limits())
    _feed(sup2, range(100))
    _feed(sup2, range(100, 106), latency_ns=2_500_000)
    mixed = [sup2.commanded(k, 2_500_000 if k == 230 else 300_000) for k in range(106, 300)]
    assert mixed.index(0) == first_ok  # one late command in the settling time: still settles


def test_the_supervisor_trips_on_consecutive_misses_before_the_drives_brake() -> None:
    sup = OverloadSupervisor(_limits(window=1000, max_misses=500))
    _feed(sup, range(1000))
    assert sup.commanded(1010, 300_000) == 0  # 9 skipped + 0: within 10
    assert sup.commanded(1022, 300_000) == OVERLOAD_CONSECUTIVE  # 11 in a row
    # a gap longer than the window fills it
    sup3 = OverloadSupervisor(_limits())
    _feed(sup3, range(150))
    assert sup3.commanded(400, 300_000) == OVERLOAD_MISS_RATE | OVERLOAD_CONSECUTIVE


def test_the_miss_rate_is_judged_over_whole_windows_only_and_disabled_limits_never_trip() -> None:
    sup = OverloadSupervisor(_limits())
    assert _feed(sup, range(0, 60, 2))[-1] == 0  # half missed, but not a window's worth seen yet
    assert _feed(sup, range(60, 120, 2))[-1] == OVERLOAD_MISS_RATE
    off = OverloadSupervisor(_limits(enabled=False))
    assert _feed(off, range(0, 400, 2))[-1] == 0 and off.state_too_old(10**9) is False


# ---- the executor with the supervisor: holds of a starved chain ------------------------------------
def _trace(cfg: dict[str, Any], skips: Any, ticks: int) -> list[dict[str, Any]]:
    """Step the node set, the nodes ``skips(k)`` left out of tick k; per tick the executor's mode,
    reason and overload bits, and the joint error against the true state."""
    rows = []
    with InProcessNodeSet(cfg, "lockstep") as ns:
        names = {s.name for s, _, _ in ns.nodes}
        hw = ns.gds.reader("hw.sensors")
        h = hw.new_value()
        ex = next(n for s, n, _ in ns.nodes if s.name == "executor")
        assert isinstance(ex, ServoTaskDecompositionNode)
        sp = LatestValue(ns.gds.reader("sp.joint_state"))
        for k in range(ticks):
            ns.step(k, only=names - skips(k))
            hw.read(h)
            e = ex.executor
            rows.append(
                {
                    "mode": int(e.mode),
                    "reason": int(e.hold_reason),
                    "causes": ex.supervisor.causes,
                    "err": float(np.abs(ex.inputs.q_d - h["q_true"]).max()),
                    "saturated": e.saturation_cycles,
                    "sp_rejections": int(sp.value["rejections_total"]) if sp.poll() or sp.published else 0,
                }
            )
    return rows


def test_a_starved_executor_holds_with_an_overload_and_resumes_when_the_chain_is_healthy() -> None:
    """The PUMA demo with the executor left out of 30 % of the ticks from 0.5 to 1.5 s: it holds
    (OVERLOAD, miss rate) within the window, stays held while starved, and resumes 0.5 s (settle_s)
    after the window's misses fell to half the limit; error below 5 mrad throughout, nothing saturated."""
    rng = np.random.default_rng(2)
    pattern = rng.random(4000) < 0.3
    rows = _trace(_lockstep("puma.yaml"), lambda k: {"executor"} if 500 <= k < 1500 and pattern[k] else set(), 3500)
    modes = np.array([r["mode"] for r in rows])
    held = np.flatnonzero(modes == Mode.HOLD)
    assert len(held) and held[-1] - held[0] + 1 == len(held)  # one hold
    assert 500 < held[0] < 1000 and held[-1] > 1500 + 500
    assert {rows[k]["reason"] for k in held} == {HoldReason.OVERLOAD}
    assert rows[held[0]]["causes"] & OVERLOAD_MISS_RATE
    assert rows[-1]["mode"] == Mode.RUNNING and rows[-1]["causes"] == 0
    assert max(r["err"] for r in rows) < 5e-3 and rows[-1]["saturated"] == 0


def test_a_state_older_than_the_laws_margin_allows_is_never_run_through_the_law() -> None:
    """At tick 800 the executor gets sample 800 only at tick 812 (12 ms > the demo's 8 ms limit): it
    holds that cycle (STALE_STATE) and the supervisor trips on the state age; with a 20 ms limit the law
    runs on."""

    def skips(k: int) -> set[str]:
        if k == 800:
            return {"executor", "kinematics"}
        if 800 < k < 812:
            return {"sp", "executor", "kinematics", "dynamics", "coordinator", "avoidance"}
        if k == 812:
            return {"arm", "sp", "kinematics", "dynamics", "coordinator", "avoidance", "operator", "prim"}
        return set()

    rows = _trace(_lockstep("puma.yaml"), skips, 900)
    assert rows[812]["mode"] == Mode.HOLD and rows[812]["reason"] == HoldReason.STALE_STATE
    assert rows[813]["reason"] == HoldReason.OVERLOAD and rows[813]["causes"] & OVERLOAD_STATE_AGE
    cfg = _lockstep("puma.yaml")
    cfg["servo"]["overload"]["max_state_age_s"] = 0.02
    relaxed = _trace(cfg, skips, 900)
    assert relaxed[812]["mode"] == Mode.RUNNING


def test_a_command_one_period_late_is_no_miss_two_are() -> None:
    """A burst of another process on the same cores makes commands a period late (a millisecond more
    delay, far inside the laws' margins): not a miss; beyond two periods it is."""
    sup = OverloadSupervisor(_limits())
    assert _feed(sup, range(200), latency_ns=1_900_000)[-1] == 0 and sup.misses_in_window == 0
    assert _feed(sup, range(200, 206), latency_ns=2_100_000)[-1] == OVERLOAD_MISS_RATE


# ---- start-up: no hold before the first motion -----------------------------------------------------
def test_supports_late_for_the_first_samples_are_no_hold_but_later_they_are() -> None:
    """Kinematics that have not yet caught up with the first samples (a real-time start: the supports'
    first cycles are cold) are those of the configuration the arm still rests in: the executor runs its
    law from its first cycle. The same gap once the arm moves is a stale_kinematics hold."""
    cfg = _lockstep("puma_cartesian.yaml")
    early = set(range(1, 8))
    late = set(range(600, 607))
    rows = _trace(cfg, lambda k: {"kinematics"} if k in early or k in late else set(), 700)
    first = next(i for i, r in enumerate(rows) if r["mode"] != int(Mode.STARTING))
    assert all(r["mode"] == int(Mode.RUNNING) for r in rows[first:600]), [r["reason"] for r in rows[first:20]]
    assert any(r["reason"] == int(HoldReason.STALE_KINEMATICS) for r in rows[600:620])
