"""Operator inputs shaped before job assignment (nasrem.operator.input_shaping): a key press is a move.

The shaper against its definition (limits, no overshoot, rate and acceleration consistent with the
position); then the real nodes stepped in this process (lockstep) with ``nasrem teleop``'s key
presses written on ``op.device`` at fixed ticks: 10 and 20 cm steps of the PUMA's tool under
operational-space control saturate no demand; the same presses passed on unshaped do.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.operator.input_shaping import InputShaper
from nasrem.td.td_node import ServoTaskDecompositionNode

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize("target", [[0.1, -0.2, 0.0005], [0.2, 0.0, -0.05]])
def test_the_shaper_reaches_the_target_within_its_limits_without_overshoot(target: list[float]) -> None:
    v_max, a_max, dt = np.array([0.25, 0.25, 0.5]), np.array([1.0, 1.0, 2.0]), 0.01
    s = InputShaper(v_max, a_max, dt)
    s.reset(np.zeros(3))
    goal = np.array(target)
    pos, vel, acc = [], [], []
    for _ in range(300):
        s.step(goal)
        pos.append(s.pos.copy())
        vel.append(s.vel.copy())
        acc.append(s.acc.copy())
    P, V, A = np.array(pos), np.array(vel), np.array(acc)
    np.testing.assert_array_equal(P[-1], goal)
    assert np.all(np.abs(V) <= v_max + 1e-12) and np.all(np.abs(A) <= a_max + 1e-12)
    assert np.all((P - goal) * np.sign(goal) <= 1e-15)  # never past the target
    # semi-implicit Euler: each step's velocity is the position's difference, each acceleration the
    # velocity's, up to the landing step (which puts the set point on the target from where it was about to stop)
    for i in range(3):
        land = int(np.argmax(P[:, i] == goal[i]))
        np.testing.assert_allclose(np.diff(P[:land, i]) / dt, V[1:land, i], atol=1e-12)
        np.testing.assert_allclose(np.diff(V[:land, i]) / dt, A[1:land, i], atol=1e-9)
        assert abs(P[land, i] - P[land - 1, i]) <= abs(V[land - 1, i]) * dt + a_max[i] * dt * dt


def _keyboard_run(presses: dict[int, list[float]], ticks: int, overrides: list[str]) -> tuple[int, float]:
    """The teleoperation demo driven by key presses (offsets at ticks): saturated cycles, max |ẋ_0|."""
    cfg = load_config(CONFIGS / "puma_teleop.yaml", ["operator.input=keyboard", *overrides])
    cfg["clock"] = "lockstep"
    with InProcessNodeSet(cfg, "lockstep") as ns:
        teleop = GlobalDataSystem.attach(ns.gds.name, ns.layout, "teleop")
        device = teleop.writer("op.device")
        setpoint = ns.gds.reader("op.setpoint")
        sp = setpoint.new_value()
        ex = next(n for s, n, _ in ns.nodes if s.name == "executor")
        assert isinstance(ex, ServoTaskDecompositionNode)
        speed = 0.0
        try:
            for k in range(ticks):
                if k in presses:
                    device.value["seq"] = k
                    device.value["offset"][:] = 0.0
                    device.value["offset"][:3] = presses[k]
                    device.value["engaged"] = True
                    device.publish(k, Status.OK)
                ns.step(k)
                setpoint.read(sp)
                speed = max(speed, float(np.linalg.norm(sp["xd_0"][:3])))
        finally:
            teleop.close()
        return ex.executor.saturation_cycles, speed


PRESSES = {
    300: [0.1, 0.0, 0.0],  # four 10 cm presses around a square
    1300: [0.1, 0.1, 0.0],
    2300: [0.0, 0.1, 0.0],
    3300: [0.0, 0.0, 0.0],
    4300: [0.0, -0.2, 0.0],  # then 20 cm steps
    5500: [0.0, 0.0, 0.0],
}


def test_key_presses_of_10_and_20_cm_are_moves_and_saturate_no_demand() -> None:
    saturated, speed = _keyboard_run(PRESSES, 6800, [])
    assert saturated == 0 and speed <= 0.25 + 1e-9, (saturated, speed)


def test_the_same_presses_unshaped_saturate() -> None:
    """The test's teeth: with limits too high to shape anything, the jumps reach the torque limits."""
    saturated, _ = _keyboard_run(PRESSES, 2300, ["operator.max_speed=[1000, 1000]", "operator.max_accel=[1e6, 1e6]"])
    assert saturated > 10
