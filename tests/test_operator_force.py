"""The operator's f_0 under hybrid_force (issue #16 item 3): teleoperation's phase machine
(nasrem.td.operator_force) against made-up wrenches, shared control's blend of the operator's press force
into the force task, and both end to end on configs/puma_force.yaml (lockstep, the real nodes in one
process) against MuJoCo's own contact force.

Tolerances: the machine's set points exactly (the same arithmetic); end to end, the pressed force within
1 N RMS of its set point once settled (issue #16's bound for the autonomous task) and no saturated demand.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from nasrem.config.sections import ForceConfig, section_of
from nasrem.config.validation import load_config
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.initial import with_start_configuration
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import ForcePhase, HoldReason, Mode
from nasrem.requests import send_request
from nasrem.run.force_metrics import ForceRecorder
from nasrem.run.runner import run_duration_s
from nasrem.td.force_task import ForceTask, ForceTaskParams
from nasrem.td.operator_force import OperatorForce
from nasrem.wm.robot import Robot

FORCE_CONFIG = "configs/puma_force.yaml"
TOOL_C_O = "operator.C_o.T_ee={xyz: [0, 0, 0.1], rpy: [0, 0, 0]}"  # C_o = C_z: the tool point in the world
SURFACE_Z = 0.26  # the tool point's height when the tip sphere touches the table [m]


def _params(**changes: Any) -> ForceTaskParams:
    return ForceTaskParams.from_config(section_of(ForceConfig, {**load_config(FORCE_CONFIG)["td"]["force"], **changes}))


class Surface:
    """A made-up stiff surface at ``SURFACE_Z`` under the tool for the machine: position control puts the
    tool where the set point says (the surface pushing back its stiffness times the depth); force control
    presses the surface in until it pushes back the force set point."""

    def __init__(self, machine: OperatorForce, stiffness_n_m: float = 1e5) -> None:
        self.m = machine
        self.k = stiffness_n_m
        self.z = 0.30  # the tool point's height [m]

    def step(self, op_z: float, press_n: float, valid: bool = True, force: float | None = None) -> HoldReason:
        """One cycle with the operator at ``op_z`` asking for ``press_n`` (``force``: the wrench's force
        along n instead of the surface's)."""
        m = self.m
        f_n = self.k * max(SURFACE_Z - self.z, 0.0) if force is None else force
        T_meas, T_d = np.eye(4), np.eye(4)
        T_meas[:3, 3] = (0.58, -0.15, self.z)
        T_d[:3, 3] = (0.58, -0.15, op_z)
        wrench = np.zeros(6)
        wrench[:3] = m.p.direction * f_n
        self.T_d = T_d
        reason = m.step(press_n, T_meas, wrench, valid, T_d, np.zeros(6), np.zeros(6))
        if reason != HoldReason.NONE:
            return reason
        if m.force_controlled:
            self.z = SURFACE_Z - float(m.p.direction @ m.f_d[:3]) / self.k if self.k > 0 else self.z
        else:
            self.z = float(T_d[2, 3])
        return reason


def test_teleoperation_approaches_presses_within_the_rate_and_releases_where_the_tool_is() -> None:
    p = _params()
    m = OperatorForce(p, 1e-3)
    s = Surface(m)
    for _ in range(10):  # free: the tool follows the operator
        assert s.step(0.27, 0.0) == HoldReason.NONE and m.phase == ForcePhase.NONE
    assert s.z == pytest.approx(0.27)
    s.step(0.27, 30.0)  # asks for more than set_point_n: an approach, guarded at its speed
    assert m.phase == ForcePhase.APPROACH
    for _ in range(6000):
        s.step(0.25, 30.0)  # the operator pushes the master on through the surface: ignored
        if m.phase == ForcePhase.PRESS:
            break
    assert m.phase == ForcePhase.PRESS and m.force_controlled
    assert 0.27 - s.z == pytest.approx(0.01, abs=1e-3)  # came down at approach_speed_m_s, not the operator's
    f = []
    for _ in range(300):
        assert s.step(0.25, 30.0) == HoldReason.NONE
        f.append(float(p.direction @ m.f_d[:3]))
    assert max(f) == pytest.approx(p.set_point_n)  # clipped: the most an operator may ask for
    rate = p.set_point_n / p.ramp_s
    assert np.abs(np.diff(f)).max() <= rate * 1e-3 + 1e-12  # a step of the master is a ramp
    for _ in range(300):
        s.step(0.25, 0.0)  # lets go
    assert m.phase == ForcePhase.NONE and not m.force_controlled and not m.f_d.any()
    assert s.T_d[2, 3] == pytest.approx(s.z)  # the clutch: the set point stays where the tool is
    s.step(0.27, 0.0)  # the master 2 cm up moves the tool 2 cm up
    assert s.z == pytest.approx(SURFACE_Z + 0.02, abs=2e-4)


def test_a_touch_while_free_is_caught_in_force_control_and_released() -> None:
    m = OperatorForce(_params(), 1e-3)
    s = Surface(m)
    phases = set()
    for k in range(1000):  # the operator drives 5 cm/s into the surface without asking for a force
        assert s.step(0.27 - 5e-5 * k, 0.0) == HoldReason.NONE
        phases.add(m.phase)
    assert ForcePhase.RELEASE in phases and ForcePhase.PRESS not in phases


@pytest.mark.parametrize(
    ("what", "reason"),
    [
        ("no surface", HoldReason.NO_CONTACT),
        ("force gone", HoldReason.CONTACT_LOST),
        ("beyond the limit while free", HoldReason.FORCE_LIMIT),
        ("wrist dropout while free", HoldReason.WRIST_FAULT),
    ],
)
def test_each_safety_event_holds_and_latches(what: str, reason: HoldReason) -> None:
    m = OperatorForce(_params(), 1e-3)
    s = Surface(m)
    got = HoldReason.NONE
    if what == "no surface":
        s.k = 0.0
        for _ in range(20_000):
            if (got := s.step(0.30, 20.0)) != HoldReason.NONE:
                break
    elif what == "force gone":
        for _ in range(6000):
            s.step(0.27, 20.0)
        assert m.phase == ForcePhase.PRESS
        for _ in range(100):
            if (got := s.step(0.27, 20.0, force=0.0)) != HoldReason.NONE:
                break
    else:
        got = s.step(0.30, 0.0, force=61.0) if "limit" in what else s.step(0.30, 0.0, valid=False)
    assert got == reason and m.phase == ForcePhase.ABORTED
    assert s.step(0.30, 0.0) == reason and not m.force_controlled  # latched
    if reason in (HoldReason.NO_CONTACT, HoldReason.CONTACT_LOST):
        assert s.T_d[2, 3] == pytest.approx(s.z)  # a position hold where it happened


def test_shared_control_blends_the_operators_press_force_into_the_task() -> None:
    """f_d = f_task + w (f_operator - f_task) while pressing; None (the operator not active) is the task's."""
    p = _params()
    forces = {}
    for f_op in (None, 10.0):
        task = ForceTask(p, 1e-3)
        T = np.eye(4)
        T[:3, 3] = (0.58, -0.15, SURFACE_Z)
        wrench = np.zeros(6)
        for k in range(1000):
            wrench[:3] = task.p.direction * (5.0 if k < 2 else float(p.direction @ task.f_d[:3]))
            assert task.step(True, T, wrench, True, T.copy(), np.zeros(6), np.zeros(6), f_op, 0.5) == HoldReason.NONE
        assert task.phase == ForcePhase.SLIDE
        forces[f_op] = float(p.direction @ task.f_d[:3])
    assert forces[None] == p.set_point_n and forces[10.0] == pytest.approx(0.5 * (p.set_point_n + 10.0))


# ---- end to end: configs/puma_force.yaml with an operator (lockstep) -------------------------------------
def _run(
    overrides: list[str],
    device: dict[int, tuple[list[float], float]],
    ticks: int,
    request: tuple[str, str] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any], tuple[int, str] | None]:
    """puma_force with an operator, stepped in one process; ``device``: tick -> (offset xyz [m], press [N])
    written on op.device. Returns hist.hw, hist.servo, the summary's force section and op.ack's answer to
    ``request`` (sent at tick 500)."""
    cfg = with_start_configuration(load_config(FORCE_CONFIG, [TOOL_C_O, *overrides]))
    cfg["clock"] = "lockstep"
    answer = None
    with InProcessNodeSet(cfg, "lockstep") as ns:
        hw, sv = ns.gds.ring_reader("hist.hw", start="oldest"), ns.gds.ring_reader("hist.servo", start="oldest")
        teleop = GlobalDataSystem.attach(ns.gds.name, ns.layout, "teleop")
        l2 = GlobalDataSystem.attach(ns.gds.name, ns.layout, "l2")
        dev = teleop.writer("op.device")
        ack = ns.gds.reader("op.ack")
        ack_value = ack.new_value()
        try:
            for k in range(ticks):
                if k in device:
                    v = dev.value
                    v["seq"], v["engaged"], v["press_n"] = k, True, device[k][1]
                    v["offset"][:] = 0.0
                    v["offset"][:3] = device[k][0]
                    dev.publish(k, Status.OK)
                if request and k == 500:
                    send_request(l2, *request)
                ns.step(k)
                if request and answer is None and ack.read(ack_value).seq:
                    answer = (int(ack_value["status"]), bytes(ack_value["message"]).decode())
        finally:
            teleop.close()
            l2.close()
        h, s = hw.new_buffer(ticks + 8), sv.new_buffer(ticks + 8)
        h, s = h[: hw.read_new(h)[0]], s[: sv.read_new(s)[0]]
    rec = ForceRecorder(cfg, np.eye(3))
    rec.on_servo(s)
    rec.on_hw(h)
    return h, s, rec.summary(), answer


def _true_force(h: np.ndarray, s: np.ndarray) -> np.ndarray:
    """MuJoCo's contact force along n = -z (world = C_z axes) at each hist.servo sample's arm sample [N]."""
    by_tick = np.full(int(h["tick"].max()) + 1, np.nan)
    by_tick[h["tick"]] = -h["contact_force"][:, 2]
    return by_tick[s["src_tick"]]


def _no_saturated_demand(s: np.ndarray) -> bool:
    return not (np.abs(s["tau_demand"]) > Robot.load("puma560").torque_limits).any()


def test_teleoperation_presses_slides_and_lets_go_on_the_table() -> None:
    """A person at `nasrem teleop`: down to 2 mm above the table, press 15 N (the tool comes down slowly
    and touches), slide 3 cm while pressing, let go, lift 2 cm."""
    down, slid = [0.0, 0.0, -0.088], [0.03, 0.0, -0.088]
    device = {
        300: (down, 0.0),
        1600: (down, 15.0),
        3200: (slid, 15.0),
        4500: (slid, 0.0),
        5000: ([0.03, 0.0, -0.068], 0.0),
    }
    h, s, force, _ = _run(
        [
            "operator.algorithm=teleoperation",
            "operator.input=keyboard",
            "operator.max_speed=[0.1, 0.5]",
            "operator.max_accel=[0.25, 2]",
        ],
        device,
        6000,
    )
    phase = s["force_phase"]
    changes = [int(phase[i]) for i in np.flatnonzero(np.diff(phase.astype(int))) + 1]
    assert changes == [ForcePhase.APPROACH, ForcePhase.PRESS, ForcePhase.RELEASE, ForcePhase.NONE], changes
    assert (s["mode"] == Mode.RUNNING).all() and _no_saturated_demand(s)
    contact = int(np.flatnonzero(phase == ForcePhase.PRESS)[0])
    f_true = _true_force(h, s)
    settled = slice(contact + 300, 4500)
    err = f_true[settled] - 15.0
    assert np.sqrt(np.mean(err**2)) <= 1.0, np.sqrt(np.mean(err**2))
    assert force["set_by"] == "operator" and force["steady_rms_error_n"] <= 1.0, force
    assert abs(s["x"][4400, 0] - s["x"][0, 0] - 0.03) <= 2e-3  # slid with the master while pressing
    assert f_true[-100:].max() == 0.0  # let go: off the table
    assert s["x"][-1, 2] == pytest.approx(SURFACE_Z + 0.02, abs=2e-3)  # 2 cm up from where it let go


def test_shared_control_presses_with_the_blend_of_task_and_operator() -> None:
    """The autonomous force task with a scripted master asking for 10 N at weight 0.5: 15 N pressed.
    R_o leaves z to the task (the master stays at the start height); operator.algorithm cannot change now."""
    overrides = ["operator.algorithm=shared", "operator.R_o=[1, 1, 0, 1, 1, 1]", "operator.script.press_n=10"]
    cfg = with_start_configuration(load_config(FORCE_CONFIG, [TOOL_C_O, *overrides]))
    ticks = int(run_duration_s(cfg, None) * cfg["servo"]["rate_hz"])
    h, s, force, answer = _run(overrides, {}, ticks, request=("operator.algorithm", "autonomous"))
    assert answer is not None and answer[0] == Status.ERROR and "fixed" in answer[1], answer
    assert s["force_phase"][-1] == ForcePhase.DONE and _no_saturated_demand(s)
    f_d = -s["f_d"][:, 2]
    sliding = s["force_phase"] == ForcePhase.SLIDE
    np.testing.assert_allclose(f_d[sliding], 15.0)
    err = _true_force(h, s)[sliding] - 15.0
    assert np.sqrt(np.mean(err**2)) <= 1.0, np.sqrt(np.mean(err**2))
    assert force["set_by"] == "shared" and force["steady_rms_error_n"] <= 1.0, force
