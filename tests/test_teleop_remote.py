"""A remote input device (``nasrem teleop zenoh:<endpoint>``, ``operator.input: remote``): the bridge is
the one writer of ``op.device``, one client at a time; when the client's liveliness token vanishes (or it
falls silent) the device is held: the set point stays where it is at zero rate, and the device is free.

First the operator's hold and clutch on the real nodes stepped in this process (lockstep, the device
written as the bridge at fixed ticks: deterministic), then the bridge's device rules against a fake
clock, then two processes on loopback standing in for two hosts: the run with its bridge, and
``nasrem teleop zenoh:...`` driven through a pseudo-terminal and killed with SIGKILL.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nasrem.config import load_config
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.nodeset import build_node_layout
from nasrem.td.td_node import ServoTaskDecompositionNode

ROOT = Path(__file__).resolve().parents[1]
TELEOP = ROOT / "configs" / "puma_teleop.yaml"
REMOTE = ["operator.input=remote"]


# ---- what "hold" is, at given ticks ---------------------------------------------------------------------------
def test_a_remote_device_is_written_by_the_bridge_and_a_local_teleop_by_teleop() -> None:
    assert build_node_layout(load_config(TELEOP, REMOTE)).record("op.device").writer == "bridge"
    assert build_node_layout(load_config(TELEOP, ["operator.input=keyboard"])).record("op.device").writer == "teleop"


#: device values written as the bridge: tick -> (x offset [m], engaged). A 10 cm move along x at 300; held
#: mid-move at 500 (the set point near its 0.25 m/s); engaged again at 1500, the offsets from zero there (the
#: bridge re-bases them: clutched, nothing moves), then 2 cm at 1700.
DEVICE = {300: (0.1, True), 500: (0.1, False), 1500: (0.0, True), 1700: (0.02, True)}


def _device_run(ticks: int) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """op.setpoint's x_0 and ẋ_0 per tick, the executor's saturated cycles, the tool's last speeds."""
    cfg = load_config(TELEOP, REMOTE)
    cfg["clock"] = "lockstep"
    with InProcessNodeSet(cfg, "lockstep") as ns:
        bridge = GlobalDataSystem.attach(ns.gds.name, ns.layout, "bridge")
        device = bridge.writer("op.device")
        setpoint = ns.gds.reader("op.setpoint")
        sp = setpoint.new_value()
        ex = next(n for s, n, _ in ns.nodes if s.name == "executor")
        assert isinstance(ex, ServoTaskDecompositionNode)
        x0, xd0 = np.zeros((ticks, 3)), np.zeros((ticks, 3))
        try:
            for k in range(ticks):
                if k in DEVICE:
                    x, engaged = DEVICE[k]
                    device.value["seq"] = k
                    device.value["offset"][:] = [x, 0, 0, 0, 0, 0]
                    device.value["engaged"] = engaged
                    device.publish(k, Status.OK)
                ns.step(k)
                setpoint.read(sp)
                x0[k], xd0[k] = sp["T_0"][:3, 3], sp["xd_0"][:3]
            servo = ns.gds.ring_reader("hist.servo", start="oldest")
            buf = servo.new_buffer(ticks + 16)
            n, _ = servo.read_new(buf)
            last = buf[:n][-50:]
        finally:
            bridge.close()
        tool_speed = np.linalg.norm(np.diff(last["x"], axis=0), axis=1) * cfg["servo"]["rate_hz"]
        return x0, xd0, ex.executor.saturation_cycles, tool_speed


def test_a_disengaged_device_holds_the_set_point_where_it_is_and_engages_again_clutched() -> None:
    x0, xd0, saturated, tool_speed = _device_run(2600)
    start = x0[299].copy()
    speed_before = np.linalg.norm(xd0[499])
    assert speed_before > 0.2, speed_before  # held mid-move, near operator.max_speed (0.25 m/s)
    # The operator (every 10 ticks) takes the hold at its cycle of tick 500: its set point of 490 is the
    # last that moved; from 500 on the set point stays there, at zero rate (no step in position).
    moving = np.flatnonzero(np.any(np.diff(x0[:1500], axis=0) != 0.0, axis=1)) + 1
    held_at = int(moving[-1])
    assert held_at == 490, held_at
    np.testing.assert_array_equal(x0[held_at:1500], np.broadcast_to(x0[held_at], (1500 - held_at, 3)))
    np.testing.assert_array_equal(xd0[500:1500], 0.0)
    held = x0[held_at]
    assert 0.02 < held[0] - start[0] < 0.09  # stopped short of the 10 cm target, where it was
    # Engaged again: clutched, nothing moves; 2 cm moves it by 2 cm from where it was held.
    np.testing.assert_array_equal(x0[1500:1700], np.broadcast_to(held, (200, 3)))
    np.testing.assert_allclose(x0[-1], held + np.array([0.02, 0, 0]), atol=1e-12)
    assert saturated == 0  # the rate's stop at the hold asks no saturated torque
    assert tool_speed.max() < 1e-3, tool_speed.max()  # the arm came to rest on the set point
