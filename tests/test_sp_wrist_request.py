"""World Modeling sets the wrist's update rate in its request to SP from TD's feedback (TN 1258 §2.1:
start and end criteria and the update rate of sensor readings; a change of setting from TD's feedback).

``configs/puma_force_idle.yaml`` asks for every 10th wrist reading while its force task does not read
the wrench (``sp.request.wrist_rate_divider: 10``). TD reports on ``td.setpoint.wrench_in_loop`` when it
does (a force segment from its approach to its retract); the coordinator then asks SP for every reading,
and for every 10th again once the segment is done. Run in one process, stepped, with a Level-2 client.
"""

from __future__ import annotations

import numpy as np
from test_force_segments import FORCE_IDLE, force_idle
from test_l2_commands import stepped, until

from nasrem.client.local import Arm
from nasrem.config import load_config
from nasrem.config.sections import run_sections
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import REQUEST_FROM_CONFIG, REQUEST_FROM_FEEDBACK, WRENCH_PHASES, ForcePhase

DIVIDER = 10
COORDINATOR_TICKS = 10  # its period, 10 ms at 1 kHz: TD's feedback is read once per period


def _ring(reader) -> np.ndarray:  # type: ignore[no-untyped-def]
    buf = reader.new_buffer(1 << 16)
    n, _ = reader.read_new(buf)
    return buf[:n]


def test_sp_reads_every_wrist_sample_from_the_approach_to_the_retract_and_every_tenth_outside() -> None:
    cfg = force_idle()
    assert run_sections(cfg).sp.request.wrist_rate_divider == DIVIDER
    with stepped(cfg) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running", 60)
        request = arm.read("wm.sp_request")
        assert int(request["wrist_rate_divider"]) == DIVIDER and int(request["origin"]) == REQUEST_FROM_CONFIG
        assert "the wrist's every 10" in arm.read("sp.ack")["message"].item().decode()
        sp = arm.gds.ring_reader("hist.sp", start="now")
        servo = arm.gds.ring_reader("hist.servo", start="now")
        hw = arm.gds.ring_reader("hist.hw", start="now")
        above = arm.read("td.progress")["plan_end_T"].copy()
        above[2, 3] -= 0.04  # 6 cm above the table: the approach's reach
        assert arm.move_pose(above, duration=1.0).status == "accepted"
        seg = arm.force_segment(set_point_n=15.0, slide_m=[0.02, 0.0, 0.0])
        assert seg.status == "accepted", seg.message
        assert seg.wait(120) == "done", seg.message
        # back to every 10th once TD lets the wrench go: its second request from TD's feedback
        assert until(lambda: int(arm.read("wm.sp_request")["sent"][REQUEST_FROM_FEEDBACK]) == 2, 10)
        request = arm.read("wm.sp_request")
        assert int(request["wrist_rate_divider"]) == DIVIDER and int(request["origin"]) == REQUEST_FROM_FEEDBACK
        assert list(request["sent"]) == [1, 0, 2]
        assert until(lambda: int(arm.read("sp.ack")["request_id"]) == int(request["request_id"]), 10)
        h_sp, h_servo, h_hw = _ring(sp), _ring(servo), _ring(hw)
    phase = h_servo["force_phase"]
    in_loop = h_servo["src_tick"][np.isin(phase, list(WRENCH_PHASES))]
    first, last = int(in_loop[0]), int(in_loop[-1])
    assert set(np.unique(phase[np.isin(phase, list(WRENCH_PHASES))]).tolist()) == set(WRENCH_PHASES)
    ticks, read_at = h_sp["tick"], h_sp["wrist_tick"]
    read = ticks[read_at == ticks]  # the samples whose wrist reading SP processed
    # Outside the window, every 10th reading only, and the wrench SP publishes at most 9 samples old.
    before = ticks < first
    assert before.sum() > 100
    assert np.all(read[read < first] % DIVIDER == 0)
    assert np.all(ticks[before] - read_at[before] < DIVIDER)
    # Inside it, every reading: from within one coordinator period (and SP's next sample) of the
    # approach's first cycle to the retract's last.
    window = (ticks >= first + COORDINATOR_TICKS + 2) & (ticks <= last)
    assert np.array_equal(read_at[window], ticks[window])
    assert np.all(read_at[(ticks >= first) & (ticks <= last)] > first - DIVIDER)
    # Every 10th again after the retract: the next reading off the divider is within a period of it.
    after = read[read > last]
    late = after[after % DIVIDER != 0]
    assert len(after) > len(late) and (len(late) == 0 or int(late.max()) <= last + COORDINATOR_TICKS + 2)
    # The wrist stayed valid throughout, and the press held its set point by MuJoCo's contact force.
    assert h_sp["wrist_valid"][ticks >= read_at[0] + DIVIDER].all()
    assert not h_servo["hold_reason"].any()
    press = h_servo["src_tick"][phase == ForcePhase.PRESS]
    contact = h_hw["contact_force"][np.isin(h_hw["tick"], press[len(press) // 2 :])]
    assert len(contact) > 100 and abs(float(np.mean(-contact[:, 2])) - 15.0) < 1.5


def test_the_wrist_rate_divider_is_set_at_run_time_and_whether_it_is_one_is_fixed() -> None:
    with stepped(force_idle()) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running", 60)
        answer = arm.set("sp.request.wrist_rate_divider", 4)
        assert answer.startswith("ok: sp.request.wrist_rate_divider = 4 applied by SP"), answer
        assert int(arm.read("wm.sp_request")["wrist_rate_divider"]) == 4
        assert "the wrist's every 4" in arm.read("sp.ack")["message"].item().decode()
        answer = arm.set("sp.request.wrist_rate_divider", 1)
        assert answer.startswith("error: sp.request.wrist_rate_divider: whether") and "fixed for a run" in answer
        answer = arm.set("sp.request.wrist_rate_divider", 0)
        assert answer.startswith("error: sp.request.wrist_rate_divider") and "0" in answer
        assert int(arm.read("wm.sp_request")["wrist_rate_divider"]) == 4


def test_at_the_default_divider_the_coordinator_reads_no_feedback_and_sp_every_wrist_reading() -> None:
    cfg = load_config(FORCE_IDLE, ["clock=lockstep", "sp.request.wrist_rate_divider=1"])
    with InProcessNodeSet(cfg, "lockstep") as ns:
        coordinator = next(spec for spec, _, _ in ns.nodes if spec.name == "coordinator")
        assert coordinator.ports is not None
        assert "td.setpoint" not in {i.record for i in coordinator.ports.inputs}
        sp = ns.gds.ring_reader("hist.sp", start="now")
        for k in range(300):
            ns.step(k)
        h = _ring(sp)
        assert len(h) > 250 and np.array_equal(h["wrist_tick"], h["tick"])
