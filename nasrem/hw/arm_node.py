"""The simulated arm's process: MuJoCo standing in for the hardware on the global data system.

Tick k (the servo period; in lockstep the arm's tick drives every node):

1. (k ≥ 1) apply the newest τ_act (zero-order hold; the command computed from sample k-1 when it
   arrived in time, else the previous one) for one period and integrate the plant,
2. sense and publish sample k on ``hw.sensors`` (raw counts, velocities, torques, wrist gauges, ids,
   timestamps) and append it with the true state to the ``hist.hw`` ring,
The arm latches the newest command at its sampling instants, as hardware on a synchronous 1 kHz bus
does: the torque computed from sample k is applied over the period that starts at tick k+1. The
sensor-to-torque latency recorded in ``hist.hw`` is the time from sample k to the moment its command
reached the actuators' input (the command's publish time); with the zero-order hold, the torque
acts from the next integration step on.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from nasrem.description.robot_description import RobotDescription
from nasrem.gds.record import ReadMeta
from nasrem.gds.status import Status
from nasrem.gds.views import FieldViews, LatestValue
from nasrem.hw.sim_arm import PlantOptions, SimulatedArm
from nasrem.initial import initial_configuration
from nasrem.records import FAULT_DROPOUT, FAULT_NAN, FAULT_SPIKE
from nasrem.runtime.node import Node, NodeContext


class ArmNode(Node):
    """The simulated arm (see the module docstring)."""

    name = "arm"

    def configure(self, ctx: NodeContext) -> None:
        cfg: dict[str, Any] = ctx.config
        desc = RobotDescription.load(cfg["robot"])
        q0 = initial_configuration(cfg)
        self.arm = SimulatedArm(desc, PlantOptions.from_config(cfg), q0=q0)
        self.dof = desc.dof
        self.period_ns = ctx.schedule.period_ns
        self.realtime = ctx.clock.kind == "realtime"
        self.sensors = ctx.gds.writer("hw.sensors")
        self.hist = ctx.gds.ring_writer("hist.hw")
        self.sample = self.hist.new_sample()
        self.cmd_reader = ctx.gds.reader("td.command")
        self.cmd = self.cmd_reader.new_value()
        self.cmd_meta = ReadMeta()
        self.tau_hold = np.zeros(self.dof)
        self.cmd_tick = -1
        self.latency_ns = -1
        self.last_seen_seq = 0
        v = self.sensors.value
        v["sensor_ids"][:] = self.arm.sensor_ids
        self.fault = LatestValue(ctx.gds.reader("fault.sensor"))
        self._out = FieldViews(self.sensors.value)
        self._hist = FieldViews(self.sample)
        self._tau_cmd = self.cmd["tau"]
        self.cpr_over_2pi = cfg["plant"]["encoder_counts_per_rev"] / (2 * np.pi)
        self.gear = np.array([lk.motor.gear_ratio for lk in desc.links])
        self._publish(-1, ctx.clock.now_ns())

    def _latch_command(self) -> None:
        """Take the newest command for the actuators (zero-order hold until the next one)."""
        self.latency_ns = -1
        if self.cmd_reader.seq() == self.last_seen_seq:
            return
        meta = self.cmd_reader.read(self.cmd, self.cmd_meta)
        if meta.seq == 0 or not meta.consistent:
            return
        self.last_seen_seq = meta.seq
        tau = self._tau_cmd
        if np.isfinite(tau).all():
            self.tau_hold[:] = tau
        self.cmd_tick = int(self.cmd["src_tick"])
        if self.realtime:
            self.latency_ns = meta.t_ns - int(self.cmd["t_sample_ns"])

    def cycle(self, tick: int, t_ns: int) -> None:
        if tick > 0:
            self._latch_command()
            self.arm.step(self.tau_hold)
        self._publish(tick, time.monotonic_ns() if self.realtime else t_ns)

    def _inject(self, tick: int, v: np.ndarray) -> None:
        """Corrupt this sample's readings as ``fault.sensor`` asks (soak tests): NaN channels, a
        position spike, a wrist dropout. The plant itself is untouched."""
        f = self.fault.value
        if not int(f["start_tick"]) <= tick <= int(f["end_tick"]):
            return
        kind, j = int(f["kind"]), int(f["joint"])
        if kind == FAULT_NAN:
            v["counts"][j] = np.nan
            v["qd"][j] = np.nan
        elif kind == FAULT_SPIKE:
            v["counts"][j] += round(float(f["value"]) * self.gear[j] * self.cpr_over_2pi)
        elif kind == FAULT_DROPOUT:
            v["gauges"][:] = np.nan

    def _publish(self, tick: int, t_sample_ns: int) -> None:
        arm, v, s = self.arm, self._out, self._hist
        arm.sense()
        sim_ns = round(arm.time_s * 1e9)
        v.tick[...] = tick
        v.sim_time_ns[...] = sim_ns
        v.t_sample_ns[...] = t_sample_ns
        v.counts[:] = arm.counts
        v.qd[:] = arm.qd_meas
        v.tau[:] = arm.tau_meas
        v.gauges[:] = arm.gauges
        self.fault.poll()
        if self.fault.published:
            self._inject(tick, self.sensors.value)
        v.q_true[:] = arm.q
        v.qd_true[:] = arm.qd
        v.tau_applied[:] = arm.tau_applied
        v.cmd_tick[...] = self.cmd_tick
        self.sensors.publish(tick, Status.OK, t_sample_ns)
        if tick < 0:
            return
        s.tick[...] = tick
        s.sim_time_ns[...] = sim_ns
        s.t_sample_ns[...] = t_sample_ns
        s.q_true[:] = arm.q
        s.qd_true[:] = arm.qd
        s.tau_applied[:] = arm.tau_applied
        s.qd_meas[:] = arm.qd_meas
        s.tau_meas[:] = arm.tau_meas
        s.wrench_true[:] = arm.wrench_true
        s.cmd_tick[...] = self.cmd_tick
        s.latency_ns[...] = self.latency_ns  # of the command latched at this tick
        s.saturated[...] = arm.saturated.any()
        self.hist.append(self.sample)
