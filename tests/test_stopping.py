"""Stopping on purpose (the overload issue, item 7): the arm comes to rest, then the processes exit.

The plan clock's ramp to rest is checked against its closed form; the executor's controlled stop and
stop-at-once on the real nodes stepped in this process (the test writes ``run.stop`` as the supervisor
does); each way of stopping a live run (Ctrl-C, ``nasrem stop``, ``nasrem stop --now``) on a lockstep
run in a subprocess, through its summary.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.config.sections import run_sections
from nasrem.errors import GdsError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import STOP_CONTROLLED, STOP_NOW, HoldReason, Mode
from nasrem.td.plan_clock import PlanClock, controlled_stop_ticks
from nasrem.td.planner import JointTrajectory, make_trajectory
from nasrem.td.td_node import ServoTaskDecompositionNode

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
DT = 0.001


def test_the_plan_clocks_stop_ramps_its_rate_to_rest_with_the_smoothstep() -> None:
    pc = PlanClock(DT, 6)
    for k in range(100):
        pc.advance(k)
    pc.stop(100, 200)
    s, rate, rate_d = [], [], []
    for k in range(100, 301):
        pc.advance(k)
        s.append(pc.s)
        rate.append(pc.rate)
        rate_d.append(pc.rate_d)
        if pc.paused:
            break
    assert pc.stopped and pc.paused and pc.rate == 0.0
    assert rate[0] == 1.0 and np.all(np.diff(rate) <= 0.0)
    # s̈ peaks at -1.875 / T (T = 0.2 s) mid-ramp; s grows by T / 2 over the ramp (the area under ṡ)
    assert min(rate_d) == pytest.approx(-1.875 / 0.2, rel=1e-3)
    assert s[-1] == pytest.approx(0.1 + 0.1, abs=1e-12)
    assert np.allclose(np.diff(s), DT * (np.array(rate[:-1]) + np.array(rate[1:])) / 2, atol=2e-7)
    with pytest.raises(RuntimeError):
        pc.resume(400, 10)


def test_a_hold_during_a_stop_ends_it_there() -> None:
    pc = PlanClock(DT, 6)
    pc.advance(0)
    pc.stop(0, 100)
    pc.advance(1)
    pc.pause()
    assert pc.stopped and not pc.stopping


def _run_with_stop(kind: int, at: int, ticks: int) -> tuple[list[dict[str, Any]], int]:
    cfg = load_config(CONFIGS / "puma.yaml")
    cfg["clock"] = "lockstep"
    rows = []
    with InProcessNodeSet(cfg, "lockstep") as ns:
        ex = next(n for s, n, _ in ns.nodes if s.name == "executor")
        assert isinstance(ex, ServoTaskDecompositionNode)
        stop = ns.gds.writer("run.stop")
        hw = ns.gds.reader("hw.sensors")
        h = hw.new_value()
        for k in range(ticks):
            if k == at:
                stop.value["kind"] = kind
                stop.value["source"] = b"test"
                stop.publish(0, Status.OK)
            ns.step(k)
            hw.read(h)
            x = ex.inputs
            rows.append(
                {
                    "mode": int(ex.executor.mode),
                    "reason": int(ex.executor.hold_reason),
                    "qd_d": x.qd_d.copy(),
                    "qdd_d": x.qdd_d.copy(),
                    "qd_true": h["qd_true"].copy(),
                    "err": float(np.abs(x.q_d - h["q_true"]).max()),
                }
            )
        return rows, ex.executor.saturation_cycles


def test_a_controlled_stop_decelerates_along_the_plan_within_its_acceleration_then_holds() -> None:
    """configs/puma.yaml stopped at 1.6 s (the arm at up to 1.7 rad/s): the set point slows to rest in
    the stop's time, its acceleration within twice the plan's peak (the plan's own plus the ramp's, by
    construction), the error stays at the run's level; then HOLD (stopped) for good, the arm at rest."""
    cfg = load_config(CONFIGS / "puma.yaml")
    plan = make_trajectory(run_sections(cfg).td.trajectory)
    assert isinstance(plan, JointTrajectory)
    v_peak, a_peak = plan.peak_rates()
    ramp = controlled_stop_ticks(plan, DT)
    at = 1600
    rows, saturated = _run_with_stop(STOP_CONTROLLED, at, at + ramp + 600)
    assert np.abs(rows[at - 1]["qd_d"]).max() > 0.5  # it was moving
    held = [k for k, r in enumerate(rows) if r["mode"] == Mode.HOLD]
    assert held and held[0] == at + ramp + 1 and held == list(range(held[0], len(rows)))
    assert {rows[k]["reason"] for k in held} == {HoldReason.STOPPED}
    during = rows[at : held[0]]
    assert np.all(np.abs(np.array([r["qdd_d"] for r in during])) <= 2 * a_peak + 1e-9)
    assert np.all(np.abs(np.array([r["qd_d"] for r in during])) <= v_peak + 1e-9)
    assert np.abs(rows[held[0] - 1]["qd_d"]).max() < 1e-9
    assert max(r["err"] for r in rows) < 5e-3 and saturated == 0
    assert np.abs(rows[-1]["qd_true"]).max() < 0.02  # at rest, held


def test_a_stop_now_holds_at_once() -> None:
    rows, saturated = _run_with_stop(STOP_NOW, 1600, 2200)
    assert rows[1599]["mode"] == Mode.RUNNING
    assert all(r["mode"] == Mode.HOLD and r["reason"] == HoldReason.STOPPED for r in rows[1600:])
    assert np.abs(rows[-1]["qd_true"]).max() < 0.05  # the hold's damping brought it to rest
    assert saturated == 0 or saturated < 50  # the brake may use the torque limits for a few cycles


# ---- each way of stopping a live run ------------------------------------------------------------------
def _start_run(tmp_path: Path) -> tuple[subprocess.Popen[bytes], Path]:
    summary = tmp_path / "summary.json"
    cmd = [sys.executable, "-m", "nasrem", "run", str(CONFIGS / "puma.yaml"), "--lockstep", "--duration", "3600"]
    proc = subprocess.Popen(
        [*cmd, "--rerun", "off", "--quiet", "--summary", str(summary)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120  # a liveness bound, not a speed one
    while time.monotonic() < deadline and proc.poll() is None:
        names = [n for n in os.listdir("/dev/shm") if n.startswith(f"nasrem_{proc.pid}_")]
        if names and _ticks(names[0]) > 1700:  # the arm moving (mid-segment)
            return proc, summary
        time.sleep(0.1)
    proc.kill()
    raise AssertionError(f"the run did not get going: {proc.stderr.read() if proc.stderr else ''}")


def _ticks(segment: str) -> int:
    """The arm's newest tick in the run's segment (-1 while it cannot be read yet)."""
    try:
        gds = GlobalDataSystem.attach_any(segment)
    except GdsError:
        return -1
    try:
        r = gds.reader("hw.sensors")
        v = r.new_value()
        r.read(v)
        return int(v["tick"])
    finally:
        gds.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("how", "kind", "source"),
    [
        ("ctrl-c", "controlled", "Ctrl-C (SIGINT)"),
        ("nasrem stop", "controlled", "nasrem stop"),
        ("nasrem stop --now", "now", "nasrem stop --now"),
    ],
)
def test_each_way_of_stopping_a_run_brings_the_arm_to_rest_and_is_a_safety_event(
    tmp_path: Path, how: str, kind: str, source: str
) -> None:
    proc, summary_path = _start_run(tmp_path)
    try:
        if how == "ctrl-c":
            proc.send_signal(signal.SIGINT)
        else:
            cmd = [sys.executable, "-m", "nasrem", "stop", *(["--now"] if "now" in how else [])]
            segment = next(n for n in os.listdir("/dev/shm") if n.startswith(f"nasrem_{proc.pid}_"))
            out = subprocess.run([*cmd, segment], capture_output=True, text=True, timeout=120)
            assert out.returncode == 0, out.stderr
            assert "stopped" in out.stdout
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    s = json.loads(summary_path.read_text())
    events = s["safety"]["events"]
    stop = [e for e in events if e["event"] == "stop"]
    assert len(stop) == 1 and stop[0]["reason"] == source and stop[0]["kind"] == kind
    held = [e for e in events if e["event"] == "hold" and e["reason"] == "stopped"]
    assert len(held) == 1 and held[0]["tick"] >= stop[0]["tick"]
    assert s["safety"]["saturation_cycles"] == 0 and s["safety"]["torque_limit_violations"] == 0
    assert not s["shm_leaked"]
