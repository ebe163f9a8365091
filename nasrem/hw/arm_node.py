"""The simulated arm's process: MuJoCo standing in for the hardware on the global data system.

Tick k (the servo period; in lockstep the arm's tick drives every node):

1. (k ≥ 1) take the newest fresh τ_act from ``td.command`` and apply it for one period (zero-order
   hold: the command computed from sample k-1 when it arrived in time, else the previous one), or
   brake when that command is too old (the command watchdog below), and integrate the plant,
2. sense and publish sample k on ``hw.sensors`` (raw counts, velocities, torques, wrist gauges, ids,
   timestamps, and the drives' state) and append it with the true state to the ``hist.hw`` ring.

The arm takes the newest command at its sampling instants, as hardware on a synchronous 1 kHz bus
does: the torque computed from sample k is applied over the period that starts at tick k+1. The
sensor-to-torque latency recorded in ``hist.hw`` is the time from sample k to the moment its command
reached the actuators' input (the command's publish time); with the zero-order hold, the torque
acts from the next integration step on.

Command watchdog (what a user of real drives expects: libfranka stops the robot after 20 missed
commands at 1 kHz, ``communication_constraints_violation``). The drives are in one of three states
(``drive_state`` of ``hw.sensors``, :data:`nasrem.interfaces.records.DRIVE_STATES`):

* ``DRIVE_OFF``: no command yet since this process started. Start-up is not a fault: the drives are
  enabled by the first command, and until then apply no torque (commands published before this
  process started, by a previous arm's executor, are not taken).
* ``DRIVE_ON``: the newest command is applied while it was computed from a sample at most
  ``plant.command_timeout_cycles`` (N) servo periods old. A command is fresh when it is a new,
  consistent publication with finite torques whose source sample (``src_tick``) is newer than the
  applied one's; a republished old sample or a NaN torque is treated like a lost packet.
* ``DRIVE_BRAKING``: the newest command is older than N periods (the executor is dead, hung, or its
  inputs stopped): the arm applies the damping-only brake of :meth:`SimulatedArm.brake`, its own
  command, and reports it as such (``cmd_tick`` = its own tick, so a monitor computing
  ``tick - cmd_tick`` sees age 0, not a stale command). The first fresh command ends the brake.

Freshness is judged by the command's source sample, counted in the arm's own cycles (plant periods),
not by wall time or tick numbers: lockstep and real time behave the same, an executor late by a few
cycles (or computing from a sample up to N periods old) never trips the brake, and when the *arm*
is late its tick jumps while its plant advances one period, so its own lateness ages nothing. The
command applied at tick k from sample s has age (samples published after s) + 1, 1 in steady state;
the brake starts at the N-th consecutive cycle without a fresh command after a command of age 1.
"""

from __future__ import annotations

import numpy as np

from nasrem.config.nodes import ArmNodeConfig
from nasrem.description.robot_description import RobotDescription
from nasrem.gds.record import ReadMeta
from nasrem.gds.status import Status
from nasrem.gds.views import FieldCopies, FieldViews, LatestValue
from nasrem.hw.sim_arm import PlantOptions, SimulatedArm
from nasrem.interfaces.vocabulary import (
    DRIVE_BRAKING,
    DRIVE_OFF,
    DRIVE_ON,
    FAULT_DROPOUT,
    FAULT_GAUGE,
    FAULT_NAN,
    FAULT_SPIKE,
)
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input

#: ``src_tick`` of "no command yet" (older than any sample).
_NO_COMMAND = -(1 << 62)


class ArmNode(Node):
    """The simulated arm (see the module docstring)."""

    name = "arm"
    Config = ArmNodeConfig

    @classmethod
    def declare(cls, config: ArmNodeConfig) -> Ports:
        """Tick k applies the executor's command of tick k-1; the soak's sensor faults come from outside."""
        return Ports(
            inputs=[Input("td.command", 1)],
            watches=["fault.sensor"],
            outputs=["hw.sensors", "hist.hw", "hist.sensors"],
            release_on_publish=["hw.sensors"],
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: ArmNodeConfig = ctx.config
        desc = RobotDescription.load(cfg.robot)
        # Where the arm stands at power-on: the node set resolved it (the plant solves no inverse kinematics).
        q0 = np.array(cfg.start_q, dtype=float)
        self.arm = SimulatedArm(desc, PlantOptions.from_config(cfg.servo, cfg.plant), q0=q0)
        self.dof = desc.dof
        self.period_ns = ctx.schedule.period_ns
        self.realtime = ctx.clock.kind == "realtime"  # the sensor-to-torque latency is a real-time figure
        self.clock = ctx.clock
        self.sensors = ctx.writer("hw.sensors")
        self.hist = ctx.ring_writer("hist.hw")
        self.sensors_hist = ctx.ring_writer("hist.sensors")  # every published hw.sensors (a run's recording)
        self.sample = self.hist.new_sample()
        self.cmd_reader = ctx.reader("td.command")
        self.cmd = self.cmd_reader.new_value()
        self.cmd_meta = ReadMeta()
        self._cmd = FieldViews(self.cmd)
        self._finite = np.zeros(self.dof, dtype=bool)
        self._all_finite = bytes([1]) * self.dof  # the bytes of an all-True bool array (see _take_command)
        #: The applied command's torque [N m] and source sample (tick).
        self.tau_cmd = np.zeros(self.dof)
        self.cmd_src = _NO_COMMAND
        self.latency_ns = -1
        # Publications made before this process started belong to a previous arm's samples.
        s = self.cmd_reader.seq()
        self.last_seen_seq = s - (s & 1)
        #: Servo periods without a fresh command that the drives tolerate (N).
        self.timeout_cycles = cfg.plant.command_timeout_cycles
        #: What the drives applied over the last period (DRIVE_*), and the newest command's age.
        self.drive_state = DRIVE_OFF
        self.cmd_age = -1
        # Ticks of the last N+1 published samples: a command's age is how many of them are newer than
        # its source sample, so ages up to N are exact and anything older reads N+2 (beyond the limit).
        self._sample_ticks = np.full(self.timeout_cycles + 1, _NO_COMMAND, dtype=np.int64)
        self._newer = np.zeros(self.timeout_cycles + 1, dtype=bool)
        self._samples = 0  # samples published so far (the index of the next one)
        self._last_sample_tick = _NO_COMMAND  # the newest published sample's tick (ticks only grow)
        self._cmd_index = 0  # index of the applied command's source sample
        v = self.sensors.value
        v["sensor_ids"][:] = self.arm.sensor_ids
        self.fault = LatestValue(ctx.reader("fault.sensor"))
        self._out = FieldViews(self.sensors.value)
        self._hist = FieldViews(self.sample)
        a, o, h = self.arm, self._out, self._hist
        self._sensed = FieldCopies([(o.qd, a.qd_meas), (o.tau, a.tau_meas), (o.gauges, a.gauges)])
        self._truth = FieldCopies([(o.q_true, a.q), (o.qd_true, a.qd), (o.tau_applied, a.tau_applied)])
        self._hist_copies = FieldCopies(
            [
                (h.q_true, a.q),
                (h.qd_true, a.qd),
                (h.tau_applied, a.tau_applied),
                (h.qd_meas, a.qd_meas),
                (h.tau_meas, a.tau_meas),
                (h.wrench_true, a.wrench_true),
                (h.contact_force, a.contact_force),
            ]
        )
        self.cpr_over_2pi = self.arm.encoder_counts_per_rev / (2 * np.pi)
        self.gear = np.array([lk.motor.gear_ratio for lk in desc.links])
        self._publish(-1, ctx.clock.now_ns())

    def _take_command(self) -> None:
        """Take the newest command for the actuators when it is fresh (see the module docstring)."""
        self.latency_ns = -1
        if self.cmd_reader.seq() == self.last_seen_seq:
            return
        meta = self.cmd_reader.read(self.cmd, self.cmd_meta)
        if meta.seq == 0 or not meta.consistent:
            return
        self.last_seen_seq = meta.seq
        c = self._cmd
        src = int(c.src_tick)
        if src <= self.cmd_src:
            return
        # All finite, compared as bytes: .all() goes through numpy's Python-level wrappers.
        np.isfinite(c.tau, out=self._finite)
        if self._finite.tobytes() != self._all_finite:
            return
        self.tau_cmd[:] = c.tau
        self.cmd_src = src
        if src >= self._last_sample_tick:  # steady state: computed from the newest sample, none newer
            self._cmd_index = self._samples - 1
        else:
            np.greater(self._sample_ticks, src, out=self._newer)
            self._cmd_index = self._samples - 1 - int(np.count_nonzero(self._newer))
        if self.realtime:
            self.latency_ns = meta.t_ns - int(c.t_sample_ns)

    def cycle(self, tick: int, t_ns: int) -> None:
        if tick > 0:
            self._take_command()
            if self.cmd_src == _NO_COMMAND:
                self.drive_state = DRIVE_OFF
                self.arm.step(self.tau_cmd)  # zeros: not enabled yet
            else:
                self.cmd_age = self._samples - self._cmd_index
                if self.cmd_age <= self.timeout_cycles:
                    self.drive_state = DRIVE_ON
                    self.arm.step(self.tau_cmd)
                else:
                    self.drive_state = DRIVE_BRAKING
                    self.arm.brake()
        self._publish(tick, self.clock.now_ns())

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
        elif kind == FAULT_GAUGE:
            v["gauges"][j] += float(f["value"])

    def _publish(self, tick: int, t_sample_ns: int) -> None:
        arm, v, s = self.arm, self._out, self._hist
        arm.sense()
        sim_ns = round(arm.time_s * 1e9)
        state = self.drive_state
        # The command source of this period: the executor's sample, the arm's own brake, or none.
        cmd_tick = tick if state == DRIVE_BRAKING else (self.cmd_src if state == DRIVE_ON else -1)
        v.tick[...] = tick
        v.sim_time_ns[...] = sim_ns
        v.t_sample_ns[...] = t_sample_ns
        v.counts[:] = arm.counts
        self._sensed.copy()  # qd, tau, gauges
        self.fault.poll()
        if self.fault.published:
            self._inject(tick, self.sensors.value)
        self._truth.copy()  # q_true, qd_true, tau_applied
        v.cmd_tick[...] = cmd_tick
        v.drive_state[...] = state
        v.cmd_age_cycles[...] = self.cmd_age
        self.sensors.publish(tick, Status.OK, t_sample_ns)
        self.sensors_hist.append(self.sensors.value)
        self._sample_ticks[self._samples % len(self._sample_ticks)] = tick
        self._last_sample_tick = tick
        self._samples += 1
        if tick < 0:
            return
        s.tick[...] = tick
        s.sim_time_ns[...] = sim_ns
        s.t_sample_ns[...] = t_sample_ns
        self._hist_copies.copy()  # q_true, qd_true, tau_applied, qd_meas, tau_meas, wrench_true, contact_force
        s.contact_depth_m[...] = arm.contact_depth_m
        s.cmd_tick[...] = cmd_tick  # braking: the arm's own tick
        s.drive_state[...] = state
        s.latency_ns[...] = self.latency_ns  # of the command taken at this tick
        s.saturated[...] = arm.any_saturated
        self.hist.append(self.sample)
