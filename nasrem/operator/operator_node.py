"""The operator interface and its input device (§2.2, table 2; §2.4.1).

The operator selects C_o (``joint``, ``end_effector`` with T_ee, ``world`` with T_w and T_ee) and
Op_algorithm (``autonomous``, ``teleoperation``, ``shared``) and may give R_o, the C_o directions the
operator commands (the rest is left to the planner and the world model's redundancy resolution). They
are published on ``op.params``.

The input device stands in for the master arm or joystick: at ``operator.rate_hz`` it produces
z_0, ż_0, z̈_0 (and f_0) in C_o on ``op.setpoint``:

- ``scripted``: a sinusoid per C_o direction around the arm's initial pose (Cartesian C_o: xyz and a
  rotation vector; joint C_o: per joint), faded in over ``operator.script.ramp_s``;
- ``keyboard``: a person drives it with ``nasrem teleop`` in another terminal, which writes key
  displacements on ``op.device``; the device adds them to the initial pose, and the set point goes
  there within ``operator.max_speed`` and ``max_accel`` (joint C_o: ``operator.joint_limit_fraction``
  of the robot's joint limits), with a consistent rate and acceleration
  (:class:`~nasrem.operator.input_shaping.InputShaper`): a key press is a move, not a jump;
- ``remote``: the same device on another host (``nasrem teleop zenoh:<endpoint>``), whose values the
  run's Zenoh bridge writes on ``op.device`` (:mod:`nasrem.bridge.device`).

**Hold.** A device value with ``engaged`` 0 (the bridge's, when the remote device's client is gone or
silent) holds the set point where it is: the shaper stops there at once (ż_0 = z̈_0 = 0; z_0 does not
move, so there is no jump; the law brings the arm to rest on it), the press goes to zero (the force
task lets go, ramped), and the device's offsets are ignored while it stays disengaged. Engaged again
(the same client's next sample, or another client), the device is clutched: its offsets, which its
writer counts from zero at the engagement (the bridge re-bases a client's values there), count from
where the hold left the set point, so engaging moves nothing and later key presses move it by their
own amounts.

f_0, the operator's force (for ``hybrid_force``, :mod:`nasrem.td.operator_force`), is a press force
along ``td.force.direction`` (C_z axes, which are C_o's: validation makes a Cartesian C_o equal to C_z in
teleoperation and shared control): the keyboard's ``press_n`` on ``op.device`` (``+``/``-`` in ``nasrem
teleop``), or ``operator.script.press_n`` faded in with the scripted motion. The executor ramps it.

Run-time changes of ``operator.*`` (``nasrem set operator.algorithm=shared``) are answered on ``op.ack``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nasrem.config.nodes import OperatorNodeConfig
from nasrem.config.sections import OperatorConfig, RunSections, TDConfig
from nasrem.errors import ConfigError
from nasrem.gds.status import Status
from nasrem.gds.views import LatestValue
from nasrem.initial import coordinate_system
from nasrem.interfaces.vocabulary import CZ_KINDS, OP_ALGORITHMS
from nasrem.operator.input_shaping import InputShaper
from nasrem.requests import RequestInbox
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.wm.kinematics import CzKinematics
from nasrem.wm.representations import so3_exp
from nasrem.wm.robot import Robot


class ScriptedMotion:
    """z_0(t) = z_c + r(t) A sin(2π f t) per direction, r a smooth fade-in over ``ramp_s``."""

    def __init__(self, amplitude: np.ndarray, frequency_hz: np.ndarray, ramp_s: float) -> None:
        self.fade = 0.0  # r(t) of the last sample
        self.a = amplitude
        self.w = 2 * math.pi * frequency_hz
        self.ramp_s = ramp_s
        self.pos = np.zeros_like(amplitude)
        self.vel = np.zeros_like(amplitude)
        self.acc = np.zeros_like(amplitude)

    def sample(self, t: float) -> None:
        """Offsets from the centre at time t [s] (positions, velocities, accelerations)."""
        if self.ramp_s > 0 and t < self.ramp_s:
            x = max(t, 0.0) / self.ramp_s  # smoothstep r = 3x² - 2x³ and its derivatives
            r, rd, rdd = 3 * x * x - 2 * x**3, (6 * x - 6 * x * x) / self.ramp_s, (6 - 12 * x) / self.ramp_s**2
        else:
            r, rd, rdd = 1.0, 0.0, 0.0
        self.fade = r
        s, c = np.sin(self.w * t), np.cos(self.w * t)
        base, base_d, base_dd = self.a * s, self.a * self.w * c, -self.a * self.w**2 * s
        self.pos[:] = r * base
        self.vel[:] = rd * base + r * base_d
        self.acc[:] = rdd * base + 2 * rd * base_d + r * base_dd


class OperatorNode(Node):
    name = "operator"
    Config = OperatorNodeConfig

    @classmethod
    def declare(cls, config: OperatorNodeConfig) -> Ports:
        """Requests and the live input device (``nasrem teleop``) come from outside the node set."""
        return Ports(
            watches=["cmd.request", "op.device"], outputs=["op.params", "op.setpoint", "op.ack", "hist.op_device"]
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: OperatorNodeConfig = ctx.config
        self.base_ns = ctx.clock.base_period_ns
        self.robot = Robot.load(cfg.robot)
        self.params_out = ctx.writer("op.params")
        self.setpoint_out = ctx.writer("op.setpoint")
        self.inbox = RequestInbox(ctx, "op.ack", cfg.document)
        self.device = LatestValue(ctx.reader("op.device"))
        self.device_log = ctx.ring_writer("hist.op_device")  # each device value taken, with its tick
        self._device_entry = self.device_log.new_sample()
        self._device_taken = False
        self.q0 = np.array(cfg.start_q, dtype=float)
        self.fixed_algorithm = cfg.td.servo_algorithm == "hybrid_force"
        self._apply(cfg.operator, cfg.td)
        self.params_out.publish(-1, Status.OK)
        self._sample(0.0)
        self.setpoint_out.publish(-1, Status.OK)

    def _apply(self, op: OperatorConfig, td: TDConfig) -> None:
        """Take the operator's parameters (at start and on ``nasrem set``); the press force's direction is
        ``td.force.direction``. The script's vectors fit C_o (checked by validation)."""
        self.op = op
        self.co = coordinate_system(self.robot, op.C_o)
        kin = CzKinematics(self.robot, self.co)
        kin.update_pose(self.q0)
        self.T_centre = kin.T.copy()
        n = self.robot.dof if self.co.kind == "joint" else 6
        amp = np.asarray(op.script.amplitude, dtype=float)
        freq = np.asarray(op.script.frequency_hz, dtype=float)
        self.script = ScriptedMotion(
            np.broadcast_to(amp, (n,)).copy(), np.broadcast_to(freq, (n,)).copy(), op.script.ramp_s
        )
        self.live_device = op.input in ("keyboard", "remote")
        self._press_script = op.script.press_n
        direction = np.asarray(td.force.direction, dtype=float)
        self._press_direction = direction / np.linalg.norm(direction) if direction.any() else direction
        if self.co.kind == "joint":
            desc = self.robot.description
            assert desc is not None
            f = op.joint_limit_fraction
            v_max, a_max = f * desc.velocity_limits(), f * desc.acceleration_limits()
        else:
            v_max = np.repeat(np.asarray(op.max_speed, dtype=float), 3)
            a_max = np.repeat(np.asarray(op.max_accel, dtype=float), 3)
        shaper = InputShaper(v_max, a_max, 1.0 / op.rate_hz)
        old = getattr(self, "shaper", None)
        if old is not None and old.pos.size == n:  # a run-time change: on from where the set point is
            shaper.reset(old.pos)
        else:
            self._device_target = np.zeros(n)
            self._clutch = np.zeros(n)  # device offset -> target, set when the device engages again
            self._clutched = False
            self._engaged = True  # (the device's zero offsets are where the set point starts)
        self.shaper = shaper
        p = self.params_out.value
        p["c_o_kind"] = CZ_KINDS[self.co.kind]
        p["op_algorithm"] = OP_ALGORITHMS[op.algorithm]
        p["T_w"][:] = self.co.T_w
        p["T_ee"][:] = self.co.T_ee
        p["R_o"][:] = np.diag(op.R_o)
        p["shared_weight"] = op.shared_weight
        p["keyboard_step"] = op.keyboard_step  # (nasrem teleop's step unless it is given --step)

    def _sample(self, t: float) -> None:
        """z_0, ż_0, z̈_0 at time t [s] into ``op.setpoint``."""
        sp = self.setpoint_out.value
        sp["kind"] = CZ_KINDS[self.co.kind]
        if self.live_device:
            press = self._follow_device()
            self.shaper.step(self._device_target)
            offset, vel, acc = self.shaper.pos, self.shaper.vel, self.shaper.acc
        else:
            self.script.sample(t)
            offset, vel, acc = self.script.pos, self.script.vel, self.script.acc
            press = self.script.fade * self._press_script
        if self.co.kind == "joint":
            sp["q_0"][:] = self.q0 + offset
            sp["qd_0"][:] = vel
            sp["qdd_0"][:] = acc
        else:
            T = sp["T_0"]
            T[:] = self.T_centre
            T[:3, 3] += offset[:3]
            T[:3, :3] = so3_exp(offset[3:]) @ self.T_centre[:3, :3]
            sp["xd_0"][:] = vel  # (the rotation vector's rate: ω for the small offsets of a device)
            sp["xdd_0"][:] = acc
        sp["f_0"][:3] = press * self._press_direction if press else 0.0
        sp["f_0"][3:] = 0.0
        sp["active"] = self.op.algorithm != "autonomous"

    def _follow_device(self) -> float:
        """The live device's target for the shaper (``_device_target``) and its press [N]; a disengaged
        device holds the set point, an engaged one after a hold is clutched (the module docstring)."""
        new = self.device.poll()
        self._device_taken = new or self._device_taken
        if not self.device.published:
            return 0.0
        v = self.device.value
        if not v["engaged"]:
            if self._engaged:  # the hold: where the set point is now, at rest
                self.shaper.reset(self.shaper.pos)
                self._device_target[:] = self.shaper.pos
                self._engaged = False
            return 0.0
        k = min(6, self._device_target.size)
        if not self._engaged:  # engaged again: its offsets (from zero there) count from where the hold left it
            self._clutch[:k] = self._device_target[:k]
            self._clutched = True
            self._engaged = True
        if self._clutched:
            np.add(v["offset"][:k], self._clutch[:k], out=self._device_target[:k])
        else:
            self._device_target[:k] = v["offset"][:k]
        return float(v["press_n"])

    def cycle(self, tick: int, t_ns: int) -> None:
        def apply(new: RunSections, key: str, value: Any) -> str:
            if self.fixed_algorithm and new.operator.algorithm != self.op.algorithm:
                raise ConfigError(
                    "operator.algorithm",
                    "fixed in a run that started under hybrid_force (the executor's force machine is "
                    "the autonomous task's or the operator's from the start); restart the run",
                )
            was, now = self.op.input, new.operator.input
            if (was == "remote") != (now == "remote"):
                raise ConfigError(
                    "operator.input",
                    f"{was} -> {now} changes op.device's writer (the bridge for remote, nasrem teleop otherwise), "
                    "which the run's layout fixed at its start; restart the run",
                )
            self._apply(new.operator, new.td)
            self.params_out.publish(tick, Status.OK)
            return f"{key} = {value!r} applied"

        self.inbox.serve(tick, apply)
        self._sample(tick * self.base_ns * 1e-9)
        if self._device_taken:  # logged for a recording's replay (nasrem.interfaces.records INPUT_LOGS)
            self._device_taken = False
            e = self._device_entry
            e["tick"] = tick
            e["value"] = self.device.value
            self.device_log.append(e)
        sp = self.setpoint_out.value
        sp["tick"] = tick
        self.setpoint_out.publish(tick, Status.OK)
