"""Operator interface, teleoperation, shared control, run-time changes and Level 2 (issue: §2.2-§2.4.1)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import nasrem
from nasrem.cli import main
from nasrem.config import load_config
from nasrem.gds.status import Status
from nasrem.initial import initial_configuration
from nasrem.operator.set_command import set_parameter
from nasrem.run import RunMonitor, run
from nasrem.runtime.supervisor import Health, Supervisor
from nasrem.wm.inverses import pseudoinverse

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def lockstep_cfg(name: str, overrides: list[str] | None = None) -> dict[str, Any]:
    cfg = load_config(CONFIGS / name, overrides)
    cfg["clock"] = "lockstep"
    return cfg


def read_history(sup: Supervisor, ring: str) -> np.ndarray:
    """Every sample of a history ring (runs here are shorter than its capacity)."""
    r = sup.gds.ring_reader(ring, start="oldest")
    buf = r.new_buffer(1 << 16)
    n, lost = r.read_new(buf)
    assert lost == 0
    return buf[:n].copy()


@pytest.mark.slow
def test_teleoperation_tracks_the_scripted_master() -> None:
    """puma_teleop: the tool follows z_0 from the input device within 3 mm RMS, 10 mm max."""
    s = run(lockstep_cfg("puma_teleop.yaml"), 4.0, quiet=True)
    assert s["exit_code"] == 0, s["stop_reason"]
    tr = s["tracking"]
    assert tr["reference"] == "commanded set point" and tr["unmatched_samples"] == 0
    assert tr["rms_cartesian_error_m"] < 3e-3, tr
    assert tr["max_cartesian_error_m"] < 10e-3, tr
    assert s["nodes"]["operator"]["cycles"] == 401  # 100 Hz over 4 s
    assert s["safety"]["hold_cycles"] == 0


@pytest.mark.slow
def test_switching_the_servo_algorithm_at_run_time_is_bumpless() -> None:
    """nasrem set td.servo_algorithm=pd_gravity mid-motion: acknowledged OK; the torque step at the
    switch is at most twice the largest cycle-to-cycle step of the 250 cycles before (and < 5 N m)."""
    answers: list[tuple[int, str]] = []
    seen: dict[str, Any] = {}

    def on_poll(sup: Supervisor, mon: RunMonitor, health: Health) -> None:
        if not answers and mon.last_tick > 1500:
            answers.append(set_parameter(sup.gds.name, "td.servo_algorithm", "pd_gravity", timeout_s=20))
            r = sup.gds.reader("td.ack")
            v = r.new_value()
            r.read(v)
            seen["ack_tick"] = int(v["tick"])
            answers.append(set_parameter(sup.gds.name, "td.servo_algorithm", "magic", timeout_s=20))
            # The command line says the same, with exit code 2 for a refused value.
            seen["cli_exit"] = main(["set", "--segment", sup.gds.name, "--timeout", "20", "td.gains.kp=-1"])

    def on_end(sup: Supervisor, mon: RunMonitor, summary: dict) -> None:
        seen["servo"] = read_history(sup, "hist.servo")

    cfg = lockstep_cfg("puma.yaml")
    s = run(cfg, 3.0, quiet=True, on_poll=on_poll, on_end=on_end)
    assert s["exit_code"] == 0
    (ok_status, ok_msg), (bad_status, bad_msg) = answers
    assert ok_status == Status.OK and "applied" in ok_msg, ok_msg
    assert bad_status == Status.ERROR and "'magic' is not one of" in bad_msg
    assert seen["cli_exit"] == 2
    servo = seen["servo"]
    ticks = servo["tick"]
    tau = servo["tau"]
    steps = np.abs(np.diff(tau, axis=0)).max(axis=1)
    # The switch happened at the executor tick of the first answer; the refusal of the second request
    # (answered later on the same record) leaves the system as it was, so look around the first.
    k = int(np.searchsorted(ticks, seen["ack_tick"]))
    before = steps[max(k - 250, 0) : k - 5].max()
    at_switch = steps[k - 3 : k + 3].max()
    # The switch lands at whatever tick the poll saw (wall time), so at a varying phase of the plan:
    # 0.87-2.37 N m at ticks 1539-1747 against 1.34-1.52 N m before (17 runs, ratio <= 1.69); an
    # unblended switch (td.switch_blend_s=0) steps 31.7 N m.
    assert at_switch <= max(2.0 * before, 0.5), (at_switch, before)
    assert at_switch < 5.0


@pytest.mark.slow
def test_position_only_operator_command_on_the_panda_holds_the_nullspace_posture() -> None:
    """Panda teleoperated with R_o = position only: the orientation and the redundancy are left to the
    world model; the joints' deviation from the posture stays out of the position task's null space."""
    cfg = lockstep_cfg("panda_shared.yaml", ["operator.algorithm=teleoperation"])
    seen: dict[str, Any] = {}

    def on_end(sup: Supervisor, mon: RunMonitor, summary: dict) -> None:
        seen["servo"] = read_history(sup, "hist.servo")

    s = run(cfg, 4.0, quiet=True, on_end=on_end)
    assert s["exit_code"] == 0 and s["safety"]["hold_cycles"] == 0
    assert s["tracking"]["rms_cartesian_error_m"] < 2e-3, s["tracking"]
    robot = nasrem.load_robot("panda")
    q0 = initial_configuration(cfg, robot)  # the IK of the first waypoint: the executor's posture
    servo = seen["servo"]
    null_dev, total_dev = [], []
    for q in servo["q"][1000::100]:
        J = robot.jacobian(q)[:3]
        N = np.eye(7) - pseudoinverse(J) @ J
        null_dev.append(np.linalg.norm(N @ (q - q0)))
        total_dev.append(np.linalg.norm(q - q0))
    assert max(total_dev) > 0.05  # the task did move the joints...
    assert max(null_dev) < 0.2 * max(total_dev), (max(null_dev), max(total_dev))  # ...not the posture


@pytest.mark.slow
def test_an_obstacle_moved_by_level_2_changes_the_avoidance_torque_within_one_dynamics_period() -> None:
    """puma_avoid: while τ_avd is active, Level 2 moves the sphere out of reach (nasrem set obstacles=...);
    τ_avd drops to zero within one dynamics period of Level 2 publishing the move."""
    seen: dict[str, Any] = {}

    def on_poll(sup: Supervisor, mon: RunMonitor, health: Health) -> None:
        if "answer" in seen:
            return
        r = sup.gds.reader("wm.avoidance")
        v = r.new_value()
        r.read(v)
        if np.abs(v["tau_avd"]).max() > 0.1:
            seen["answer"] = set_parameter(
                sup.gds.name, "obstacles", "[{center: [3.0, 3.0, 3.0], radius: 0.08, eta: 0.1, rho0: 0.15}]", 20
            )

    def on_end(sup: Supervisor, mon: RunMonitor, summary: dict) -> None:
        seen["servo"] = read_history(sup, "hist.servo")
        ack = sup.gds.reader("l2.ack")
        v = ack.new_value()
        ack.read(v)
        seen["moved_tick"] = int(v["tick"])

    cfg = lockstep_cfg("puma_avoid.yaml")
    s = run(cfg, 6.0, quiet=True, on_poll=on_poll, on_end=on_end)
    assert s["exit_code"] == 0
    status, msg = seen["answer"]
    assert status == Status.OK, msg
    servo, moved = seen["servo"], seen["moved_tick"]
    active = np.abs(servo["tau_avd"]).max(axis=1) > 0.0
    ticks = servo["src_tick"]
    assert active[ticks < moved].any(), "avoidance was never active before the move"
    after = ticks[(ticks >= moved) & ~active]
    assert after.size, "τ_avd never dropped after the move"
    dynamics_ticks = round(cfg["wm"]["dynamics"]["period_s"] * cfg["servo"]["rate_hz"])
    assert after[0] - moved <= dynamics_ticks + 1, (moved, after[0])
    assert not active[ticks >= after[0]].any()


def test_keyboard_input_device_publishes_key_displacements() -> None:
    """`nasrem teleop`: key presses move the commanded pose in C_o by the step, on op.device."""
    from nasrem.gds.global_data_system import GlobalDataSystem
    from nasrem.operator.teleop import KeyboardDevice
    from nasrem.records import build_layout

    layout = build_layout(6)
    owner = GlobalDataSystem.create(layout)
    try:
        dev_gds = GlobalDataSystem.attach(owner.name, layout, process="teleop")
        device = KeyboardDevice(dev_gds, step=0.01)
        for key in "wwdrx":  # x is not a key: ignored
            assert device.press(key)
        r = owner.reader("op.device")
        v = r.new_value()
        r.read(v)
        np.testing.assert_allclose(v["offset"], [0.02, -0.01, 0.01, 0, 0, 0])
        assert int(v["seq"]) == 4 and bool(v["engaged"])
        device.press(" ")
        r.read(v)
        np.testing.assert_allclose(v["offset"], 0.0)
        assert not device.press("q")
        dev_gds.close()
    finally:
        owner.close()


def test_scripted_master_motion_is_smooth_and_consistent() -> None:
    """The input device's z_0, ż_0, z̈_0 agree with each other (finite differences) through the fade-in."""
    from nasrem.operator.operator_node import ScriptedMotion

    m = ScriptedMotion(np.array([0.05, 0.02]), np.array([0.3, 0.5]), ramp_s=1.0)
    h = 1e-5
    for t in (0.2, 0.7, 1.5, 3.3):
        m.sample(t + h)
        p1, v1 = m.pos.copy(), m.vel.copy()
        m.sample(t - h)
        p0, v0 = m.pos.copy(), m.vel.copy()
        m.sample(t)
        np.testing.assert_allclose(m.vel, (p1 - p0) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(m.acc, (v1 - v0) / (2 * h), atol=1e-4)
    m.sample(0.0)
    np.testing.assert_allclose([m.pos, m.vel], 0.0)
