"""Operator interface, teleoperation, shared control, run-time changes and Level 2 (issue: §2.2-§2.4.1).

The multi-process runs are lockstep, but a change requested from ``on_poll`` lands at whatever tick the
chain has reached when the supervisor polls (wall time): those tests check only what holds at any tick.
What a change does at a given tick is checked on its twin, the node set stepped in this process
(:class:`nasrem.inprocess.InProcessNodeSet`) with the request written at a chosen tick: deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import nasrem
from nasrem.cli import main
from nasrem.config import load_config
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.initial import initial_configuration
from nasrem.inprocess import InProcessNodeSet
from nasrem.operator.set_command import set_parameter
from nasrem.requests import send_request
from nasrem.run import RunMonitor, run
from nasrem.runtime.supervisor import Health, Supervisor
from nasrem.wm.inverses import pseudoinverse

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
#: How long ``nasrem set`` waits for its answer in these runs [s]: a liveness bound only (the owner
#: answers at its next cycle).
ANSWER_TIMEOUT_S = 120.0


def lockstep_cfg(name: str, overrides: list[str] | None = None) -> dict[str, Any]:
    cfg = load_config(CONFIGS / name, overrides)
    cfg["clock"] = "lockstep"
    return cfg


def read_history(sup: Supervisor | InProcessNodeSet, ring: str) -> np.ndarray:
    """Every sample of a history ring (runs here are shorter than its capacity)."""
    r = sup.gds.ring_reader(ring, start="oldest")
    buf = r.new_buffer(1 << 16)
    n, lost = r.read_new(buf)
    assert lost == 0
    return buf[:n].copy()


def stepped_with_request(
    cfg: dict[str, Any],
    ticks: int,
    key: str,
    value: str,
    at_tick: int | None = None,
    ack: str = "td.ack",
    when: Callable[[np.ndarray], bool] | None = None,
) -> tuple[np.ndarray, tuple[int, int, str] | None]:
    """The node set of ``cfg`` stepped in this process for ``ticks`` ticks, with ``nasrem set key=value``
    written before tick ``at_tick`` (or before the tick after the first whose hist.servo sample makes
    ``when(sample)`` true); hist.servo of the run and the answer (tick, status, message) on ``ack``."""
    with InProcessNodeSet(cfg, "lockstep") as ns:
        cli = GlobalDataSystem.attach(ns.gds.name, ns.layout, "l2")
        ns.handles.append(cli)
        watch = ns.gds.ring_reader("hist.servo", start="oldest")
        buf = watch.new_buffer(64)
        sent = False
        for k in range(ticks):
            if not sent and at_tick is not None and k == at_tick:
                send_request(cli, key, value)
                sent = True
            ns.step(k)
            if not sent and when is not None:
                n, _ = watch.read_new(buf)
                if n and when(buf[:n]):
                    send_request(cli, key, value)
                    sent = True
        hist = read_history(ns, "hist.servo")
        r = ns.gds.reader(ack)
        v = r.new_value()
        answer = None
        if r.read(v).seq:
            answer = int(v["tick"]), int(v["status"]), v["message"].item().decode("utf-8", "replace")
    return hist, answer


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


#: pd_gravity's static error under the PUMA's friction (7.1 mrad) is above puma.yaml's 5 mrad goal: a switch
#: to it is refused there (nasrem.td.torque_gains), so these runs relax the goal.
PD_GRAVITY_GOAL = "goals.max_joint_error_rad=0.02"


@pytest.mark.slow
def test_switching_the_servo_algorithm_at_run_time_is_bumpless() -> None:
    """nasrem set td.servo_algorithm=pd_gravity mid-motion on a running system: acknowledged OK, a bad
    value refused with the config's message, the command line's exit code 2 for it; the switch is not a
    jump. It lands at whatever tick the poll saw, so only what holds at every tick is checked here: the
    torque step at the switch is well below an unblended switch's (24.9-31.9 N m over the plan's phases).
    The bound at given ticks is the in-process twin's (below)."""
    answers: list[tuple[int, str]] = []
    seen: dict[str, Any] = {}

    def on_poll(sup: Supervisor, mon: RunMonitor, health: Health) -> None:
        if not answers and mon.last_tick > 1500:
            answers.append(set_parameter(sup.gds.name, "td.servo_algorithm", "pd_gravity", ANSWER_TIMEOUT_S))
            r = sup.gds.reader("td.ack")
            v = r.new_value()
            r.read(v)
            seen["ack_tick"] = int(v["tick"])
            answers.append(set_parameter(sup.gds.name, "td.servo_algorithm", "magic", ANSWER_TIMEOUT_S))
            # The command line says the same, with exit code 2 for a refused value.
            timeout = str(ANSWER_TIMEOUT_S)
            seen["cli_exit"] = main(["set", "--segment", sup.gds.name, "--timeout", timeout, "td.gains.kp=-1"])

    def on_end(sup: Supervisor, mon: RunMonitor, summary: dict) -> None:
        seen["servo"] = read_history(sup, "hist.servo")

    cfg = lockstep_cfg("puma.yaml", [PD_GRAVITY_GOAL])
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
    assert ticks[k] == seen["ack_tick"] > 1500
    at_switch = steps[k - 3 : k + 3].max()
    # Measured: 0.87-2.37 N m at ticks 1539-1747 (17 runs); in process at most 3.5 N m (at tick 1846, of
    # ticks 1501-2100 every 7th and 1838-1856 each), where the plan's own step is 2.0 N m.
    assert at_switch < 10.0, at_switch


SWITCH_TICKS = (1539, 1846)  # mid-motion; at 1846 the plan's own torque step peaks (2.0 N m, 1.6 before)


@pytest.mark.slow
def test_switching_the_servo_algorithm_at_a_given_tick_adds_no_torque_step() -> None:
    """The lockstep twin of the run-time switch: td.servo_algorithm=pd_gravity requested before a chosen
    tick of the node set stepped in process. The switch's own torque step (the cycle-to-cycle step beyond
    the unswitched run's at the same ticks) is under a tenth of an unblended switch's (td.switch_blend_s=0),
    and the torque step itself stays under 5 N m. (Measured: 0.89 and 1.95 N m against 31.9 and 26.9.)"""
    last = max(SWITCH_TICKS) + 10
    ref, _ = stepped_with_request(
        lockstep_cfg("puma.yaml", [PD_GRAVITY_GOAL]), last, "td.servo_algorithm", "pd_gravity", None
    )
    for at in SWITCH_TICKS:
        own = {}
        for blend in ("0.05", "0"):
            cfg = lockstep_cfg("puma.yaml", [f"td.switch_blend_s={blend}", PD_GRAVITY_GOAL])
            servo, answer = stepped_with_request(cfg, last, "td.servo_algorithm", "pd_gravity", at)
            assert answer is not None and answer[:2] == (at, Status.OK), answer
            assert "applied" in answer[2], answer
            assert np.array_equal(servo["tick"], ref["tick"])
            tau, tau_ref = servo["tau"], ref["tau"]
            np.testing.assert_array_equal(tau[:at], tau_ref[:at])  # the same run up to the switch
            window = slice(at - 3, at + 3)  # steps[i] is tau[i + 1] - tau[i]: the switch's is at - 1
            own[blend] = np.abs(np.diff(tau - tau_ref, axis=0)).max(axis=1)[window].max()
            if blend != "0":
                step = np.abs(np.diff(tau, axis=0)).max(axis=1)[window].max()
                assert step < 5.0, (at, step)
        assert own["0"] > 20.0, (at, own)  # the comparison is not vacuous: unblended, the law's torques differ
        assert own["0.05"] < 0.1 * own["0"], (at, own)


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
    """puma_avoid: once τ_avd is active, Level 2 moves the sphere out of reach (nasrem set obstacles=...);
    τ_avd drops to zero within one dynamics period of Level 2 publishing the move, and stays zero (the
    path passes the sphere twice). The move lands at whatever tick the poll saw (the first window is
    active over ticks 1656-2327): the checks hold at any tick; the twin below moves it at given ticks."""
    seen: dict[str, Any] = {}

    def on_poll(sup: Supervisor, mon: RunMonitor, health: Health) -> None:
        if "answer" in seen:
            return
        if "ring" not in seen:  # every servo sample, not the record's value when polled: no window is missed
            seen["ring"] = sup.gds.ring_reader("hist.servo", start="oldest")
            seen["buf"] = seen["ring"].new_buffer(1 << 16)
        n, _ = seen["ring"].read_new(seen["buf"])
        if n and np.abs(seen["buf"]["tau_avd"][:n]).max() > 0.1:
            seen["answer"] = set_parameter(sup.gds.name, "obstacles", FAR_OBSTACLE, ANSWER_TIMEOUT_S)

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


FAR_OBSTACLE = "[{center: [3.0, 3.0, 3.0], radius: 0.08, eta: 0.1, rho0: 0.15}]"


@pytest.mark.slow
@pytest.mark.parametrize("delay", [5, 60])  # ticks after τ_avd first exceeds 0.1 N m: two dynamics phases
def test_an_obstacle_moved_at_a_given_tick_stops_the_avoidance_torque_within_one_dynamics_period(delay: int) -> None:
    """The lockstep twin of the Level 2 move, in process: requested ``delay`` ticks into the first window
    of avoidance, answered OK at the tick Level 2 applied it; τ_avd is zero from at most one dynamics
    period after that tick on, through the second pass by the sphere (ticks 4655-5303 unmoved)."""
    cfg = lockstep_cfg("puma_avoid.yaml")
    dynamics_ticks = round(cfg["wm"]["dynamics"]["period_s"] * cfg["servo"]["rate_hz"])
    first: list[int] = []  # the first tick with τ_avd > 0.1 N m

    def avoiding(samples: np.ndarray) -> bool:
        if not first:
            hit = np.flatnonzero(np.abs(samples["tau_avd"]).max(axis=1) > 0.1)
            if hit.size:
                first.append(int(samples["tick"][hit[0]]))
        return bool(first) and int(samples["tick"][-1]) >= first[0] + delay

    servo, answer = stepped_with_request(cfg, 5400, "obstacles", FAR_OBSTACLE, ack="l2.ack", when=avoiding)
    assert answer is not None and answer[1] == Status.OK, answer
    moved = answer[0]
    active = np.abs(servo["tau_avd"]).max(axis=1) > 0.0
    ticks = servo["src_tick"]
    assert active[ticks < moved].any() and active[(ticks >= moved - 1) & (ticks < moved)].all(), moved
    after = ticks[(ticks >= moved) & ~active]
    assert after.size and after[0] - moved <= dynamics_ticks + 1, (moved, after[:1])
    assert not active[ticks >= after[0]].any()


def test_keyboard_input_device_publishes_key_displacements() -> None:
    """`nasrem teleop`: key presses move the commanded pose in C_o by the step and set the press force
    (hybrid_force's f_0), on op.device."""
    from nasrem.gds.global_data_system import GlobalDataSystem
    from nasrem.nodeset import build_node_layout
    from nasrem.operator.teleop import KeyboardDevice

    layout = build_node_layout(load_config(CONFIGS / "puma_teleop.yaml"))
    owner = GlobalDataSystem.create(layout)
    try:
        dev_gds = GlobalDataSystem.attach(owner.name, layout, process="teleop")
        device = KeyboardDevice(dev_gds, step=0.01, force_step=5.0)
        for key in "wwdr+=-x":  # x stops the run (the caller's): nothing published
            assert device.press(key)
        r = owner.reader("op.device")
        v = r.new_value()
        r.read(v)
        np.testing.assert_allclose(v["offset"], [0.02, -0.01, 0.01, 0, 0, 0])
        assert float(v["press_n"]) == 5.0  # + and = press harder, - lighter
        assert int(v["seq"]) == 7 and bool(v["engaged"])
        for _ in range(3):
            device.press("-")
        r.read(v)
        assert float(v["press_n"]) == 0.0  # never a pull
        device.press("+")
        device.press(" ")
        r.read(v)
        np.testing.assert_allclose(v["offset"], 0.0)
        assert float(v["press_n"]) == 0.0
        assert not device.press("q")
        dev_gds.close()
    finally:
        owner.close()


def test_teleop_takes_the_runs_keyboard_step() -> None:
    """``operator.keyboard_step`` reaches ``nasrem teleop`` through op.params (its default without --step)."""
    from nasrem.inprocess import InProcessNodeSet
    from nasrem.operator.teleop import DEFAULT_STEP, run_keyboard_step

    cfg = load_config(CONFIGS / "puma_teleop.yaml", ["clock=lockstep", "operator.keyboard_step=0.025"])
    with InProcessNodeSet(cfg, "lockstep", names=("operator",)) as ns:
        assert run_keyboard_step(ns.gds) == 0.025
    assert DEFAULT_STEP == 0.01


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
