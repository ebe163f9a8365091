"""The simulated arm's node on a real segment (no processes): its command watchdog and brake.

The arm node is stepped in this process (:class:`nasrem.inprocess.InProcessNodeSet`); the test plays the
executor by writing ``td.command`` itself, or steps the real executor and leaves it out for a while
(a dead executor). Bounds used here:

* braking: |τ| within the torque limits, and θ̇ᵀτ ≤ 0 (the brake only takes energy out);
* the speed decays: joint 1 of the PUMA (vertical axis: no gravity load) to < 1 % of its speed at
  the brake's onset within 30 brake time constants; the loaded joints to the gravity sag
  T_b M⁻¹ g (what a damping-only brake leaves), within 20 %.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.description.robot_description import RobotDescription
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.hw.arm_node import ArmNode
from nasrem.hw.sim_arm import PlantOptions, SimulatedArm
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import DRIVE_BRAKING, DRIVE_OFF, DRIVE_ON
from nasrem.run import RunMonitor
from nasrem.runtime.node import NodeContext
from nasrem.soak import command_age_cycles
from nasrem.wm.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
PUMA = ROOT / "configs" / "puma.yaml"
SPIN = np.array([60.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # [N m] on joint 1 (vertical axis; dry friction 26 N m)


def my_segments() -> set[str]:
    mine = f"nasrem_{os.getpid()}_"
    return {n for n in os.listdir("/dev/shm") if n.startswith(mine)}


class ArmBench:
    """The arm node alone on a segment, with the test as its executor."""

    def __init__(self, overrides: list[str] | None = None) -> None:
        self.ns = InProcessNodeSet(load_config(PUMA, overrides), "lockstep", names=("arm",))
        node = self.ns.nodes[0][1]
        assert isinstance(node, ArmNode)
        self.node = node
        self.executor = GlobalDataSystem.attach(self.ns.gds.name, self.ns.layout, "executor")
        self.cmd = self.executor.writer("td.command")
        self.hw = self.ns.gds.reader("hw.sensors")
        self.h = self.hw.new_value()
        self.limits = node.arm.torque_limits
        self.tick = -1

    def command(self, src: int, tau: np.ndarray) -> None:
        v = self.cmd.value
        v["tick"] = src
        v["src_tick"] = src
        v["tau"][:] = tau
        self.cmd.publish(src, Status.OK)

    def step(self, tick: int | None = None) -> np.ndarray:
        """One arm cycle (the next tick unless given); returns its hw.sensors sample."""
        self.tick = self.tick + 1 if tick is None else tick
        self.ns.step(self.tick)
        self.hw.read(self.h)
        return self.h

    def hold_and_spin(self) -> np.ndarray:
        """MuJoCo's bias force at the plant's state (holds the arm) plus SPIN on joint 1."""
        return self.node.arm.data.qfrc_bias + SPIN

    def close(self) -> None:
        self.executor.close()
        self.ns.close()


@pytest.fixture
def bench() -> Iterator[ArmBench]:
    b = ArmBench()
    yield b
    b.close()


def test_no_torque_and_no_brake_before_the_first_command(bench: ArmBench) -> None:
    h = bench.h
    for _ in range(100):
        bench.step()
        assert int(h["drive_state"]) == DRIVE_OFF and int(h["cmd_tick"]) == -1 and int(h["cmd_age_cycles"]) == -1
        assert not h["tau_applied"].any()
    assert np.abs(h["qd_true"]).max() > 0.05  # the unpowered arm falls: it was not braked


@pytest.mark.parametrize("timeout", [20, 5])
def test_the_arm_brakes_at_the_nth_cycle_without_a_fresh_command_and_resumes_on_the_next(timeout: int) -> None:
    b = ArmBench([f"plant.command_timeout_cycles={timeout}"])
    try:
        h = b.step(0)
        for k in range(1, 301):  # the executor: a fresh command from the newest sample every cycle
            b.command(k - 1, b.hold_and_spin())
            h = b.step()
            assert int(h["drive_state"]) == DRIVE_ON and int(h["cmd_tick"]) == k - 1 and int(h["cmd_age_cycles"]) == 1
        last = b.cmd.value["tau"].copy()
        last_src = b.tick - 1
        assert abs(float(h["qd_true"][0])) > 1.0  # joint 1 spun up
        # The executor stops: the last command is applied for timeout - 1 more cycles ...
        for m in range(1, timeout):
            h = b.step()
            assert int(h["drive_state"]) == DRIVE_ON, m
            assert int(h["cmd_tick"]) == last_src and int(h["cmd_age_cycles"]) == m + 1
            assert np.array_equal(h["tau_applied"], np.clip(last, -b.limits, b.limits))
        # ... and the timeout-th cycle without a fresh one brakes: the arm's own command.
        qd_onset = abs(float(h["qd_true"][0]))
        speeds = []
        for m in range(300):
            qd = h["qd_true"].copy()  # the velocity the brake torque is computed from
            h = b.step()
            assert int(h["drive_state"]) == DRIVE_BRAKING, m
            assert int(h["cmd_tick"]) == b.tick and int(h["cmd_age_cycles"]) == timeout + 1 + m
            tau = h["tau_applied"]
            assert np.all(np.abs(tau) <= b.limits)
            assert float(qd @ tau) <= 0.0  # the brake only takes energy out
            speeds.append(abs(float(h["qd_true"][0])))
        assert speeds[0] < qd_onset and speeds[-1] < 0.01 * qd_onset, (qd_onset, speeds[::30])
        assert max(speeds[1:]) <= speeds[0]  # joint 1 never speeds up again while braking
        # Fresh commands again: applied from the next cycle on.
        b.command(b.tick, b.hold_and_spin())
        sent = b.cmd.value["tau"].copy()
        h = b.step()
        assert int(h["drive_state"]) == DRIVE_ON and int(h["cmd_tick"]) == b.tick - 1
        assert int(h["cmd_age_cycles"]) == 1
        assert np.array_equal(h["tau_applied"], np.clip(sent, -b.limits, b.limits))
    finally:
        b.close()


def test_a_late_executor_never_trips_the_brake(bench: ArmBench) -> None:
    """Commands every 20th cycle, or each from a sample 20 cycles old: ages up to 20, no brake."""
    h = bench.step(0)
    ages = []
    for k in range(1, 400):
        if k % 20 == 1:
            bench.command(k - 1, bench.hold_and_spin())
        h = bench.step()
        assert int(h["drive_state"]) == DRIVE_ON, k
        ages.append(int(h["cmd_age_cycles"]))
    assert max(ages) == 20
    for k in range(400, 600):
        bench.command(k - 20, bench.hold_and_spin())
        h = bench.step()
        assert int(h["drive_state"]) == DRIVE_ON and int(h["cmd_age_cycles"]) == 20
    bench.command(599 - 20, bench.hold_and_spin())  # the same sample again: not fresh
    h = bench.step()
    assert int(h["drive_state"]) == DRIVE_BRAKING


def test_republished_samples_and_non_finite_torques_are_not_fresh(bench: ArmBench) -> None:
    bench.step(0)
    bench.command(0, bench.hold_and_spin())
    good = np.clip(bench.cmd.value["tau"], -bench.limits, bench.limits)
    bench.step()
    for m in range(2, 21):
        # A new publication of an old sample (another torque), or a new sample with NaN torques:
        # neither is taken, and neither resets the age of the command of sample 0.
        if m % 2:
            bench.command(0, 2 * good)
        else:
            bench.command(m - 1, np.full(6, np.nan))
        h = bench.step()
        assert int(h["drive_state"]) == DRIVE_ON and int(h["cmd_age_cycles"]) == m
        assert int(h["cmd_tick"]) == 0 and np.array_equal(h["tau_applied"], good)
    bench.command(20, np.full(6, np.nan))
    h = bench.step()
    assert int(h["drive_state"]) == DRIVE_BRAKING and np.isfinite(h["tau_applied"]).all()


def test_the_arm_being_late_does_not_age_the_command(bench: ArmBench) -> None:
    """Real time: a late arm skips ticks, but its plant advanced one period: the command is 1 cycle old."""
    bench.step(0)
    bench.command(0, bench.hold_and_spin())
    h = bench.step(50)
    assert int(h["drive_state"]) == DRIVE_ON and int(h["cmd_age_cycles"]) == 1
    bench.command(50, bench.hold_and_spin())
    for k in range(1, 20):
        h = bench.step(50 + 40 * k)  # the executor dead, the arm 40 ticks late each cycle
        assert int(h["drive_state"]) == DRIVE_ON and int(h["cmd_age_cycles"]) == k
    h = bench.step()
    assert int(h["drive_state"]) == DRIVE_ON and int(h["cmd_age_cycles"]) == 20
    h = bench.step()
    assert int(h["drive_state"]) == DRIVE_BRAKING


def test_a_restarted_arm_does_not_take_the_previous_arms_command(bench: ArmBench) -> None:
    bench.step(0)
    bench.command(0, bench.hold_and_spin())
    h = bench.step()
    assert int(h["drive_state"]) == DRIVE_ON
    ns = bench.ns
    again = GlobalDataSystem.attach(ns.gds.name, ns.layout, "arm")  # as a restarted arm process would
    try:
        spec, _, clock = ns.nodes[0]
        node = ArmNode()
        node.configure(NodeContext("arm", again, spec.config, spec.schedule, clock, ports=spec.ports))
        node.cycle(2, 2 * ns.base_ns)
        bench.hw.read(bench.h)
        assert int(bench.h["drive_state"]) == DRIVE_OFF and not bench.h["tau_applied"].any()
    finally:
        again.close()


def test_a_dead_executor_is_braked_and_the_soak_measure_sees_the_stale_cycles() -> None:
    """The real chain in lockstep; the executor is left out for 1000 cycles (as if killed)."""
    cfg = load_config(PUMA)
    n = cfg["plant"]["command_timeout_cycles"]
    dead = range(1500, 2500)
    before = my_segments()
    with InProcessNodeSet(cfg, "lockstep") as ns:
        everyone = {s.name for s, _, _ in ns.nodes}
        ring = ns.gds.ring_reader("hist.hw", start="oldest")
        buf = ring.new_buffer(4096)
        for k in range(3000):
            ns.step(k, only=everyone - {"executor"} if k in dead else None)
        count, lost = ring.read_new(buf)
        limits = ns.nodes[[s.name for s, _, _ in ns.nodes].index("arm")][1].arm.torque_limits  # type: ignore[attr-defined]
    assert my_segments() == before
    hw = buf[:count]
    assert lost == 0 and count == 3000 and np.array_equal(hw["tick"], np.arange(3000))
    age = command_age_cycles(hw)
    braking = hw["cmd_tick"] == hw["tick"]
    first_brake = dead.start + n  # the arm still applies the command of sample 1499 over ticks 1500..1519
    assert np.flatnonzero(braking).tolist() == list(range(first_brake, dead.stop + 1))
    assert np.array_equal(hw["drive_state"] == DRIVE_BRAKING, braking)
    # The run monitor counts the brake as a safety event, with its start and its release.
    mon = RunMonitor(cfg, Robot.load(cfg["robot"]))
    mon._on_hw(hw)
    assert mon.brake_cycles == braking.sum()
    arm_events = [(e["event"], e["tick"]) for e in mon.events if e["source"] == "arm"]
    assert arm_events == [("brake", first_brake), ("release", dead.stop + 1)]
    # The measure the soak reports: the stale command reached exactly n cycles, then the brake (age 0).
    assert age[1:].max() == n and age[first_brake - 1] == n and not age[braking].any()
    assert (age[dead.stop + 1 :] == 1).all()  # commands resumed, each from the previous sample
    assert (np.abs(hw["tau_applied"][braking]) <= limits).all()
    # Braking slows the arm from its tracking speed to the gravity sag.
    speed = np.abs(hw["qd_true"]).max(axis=1)
    assert speed[first_brake] > 0.5 and speed[first_brake + 300 : dead.stop].max() < 0.1


@pytest.mark.parametrize("robot", ["puma560", "panda", "stanford"])
def test_the_brake_is_stable_and_leaves_only_the_gravity_sag(robot: str) -> None:
    """From 1 rad/s on every joint: the speed decays to the sag T_b M⁻¹ g, never oscillating up,
    on light joints too (the Panda has no motor inertia; the Stanford arm no torque limits)."""
    desc = RobotDescription.load(robot)
    opts = PlantOptions(brake_time_constant_s=0.01)
    lo, hi = desc.position_limits()
    arm = SimulatedArm(desc, opts, q0=(lo + hi) / 2)
    arm.reset((lo + hi) / 2, np.ones(desc.dof))
    power = []
    qd = np.zeros(desc.dof)
    for _ in range(400):  # 40 brake time constants
        qd[:] = arm.qd
        arm.brake()
        assert np.all(np.abs(arm.tau_applied) <= arm.torque_limits)
        assert not arm.saturated.any()
        power.append(float(qd @ arm.tau_applied))
    assert max(power) <= 0.0  # dissipative at every step
    # Steady state: θ̇ = -T_b M⁻¹ (g + friction); friction only slows it, so |θ̇| <= T_b |M⁻¹ g|.
    d = mujoco.MjData(arm.model)
    d.qpos[:] = arm.q
    mujoco.mj_forward(arm.model, d)
    M = np.zeros((desc.dof, desc.dof))
    mujoco.mj_fullM(arm.model, d, M)
    sag = opts.brake_tau_s * np.linalg.solve(M, d.qfrc_bias)
    assert np.abs(arm.qd).max() <= 1.2 * np.abs(sag).max() + 1e-3, (arm.qd, sag)
