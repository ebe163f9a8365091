"""The Servo Task Decomposition process (§2.4): job assignment, planning and the executor.

Each servo tick, triggered by the kinematics support's publication for the newest sample:

- **job assignment** (§2.4.1): with Op_algorithm ``autonomous`` the set points come from the planner
  (teleoperation and shared control are the operator's, see ``op.params``),
- **planning** (§2.4.2): the set point z_d, ż_d, z̈_d and jerk at the sample's time, published on
  ``td.setpoint`` (the dynamics support computes τ_model from it),
- **executor** (§2.4.3): checks that its inputs are fresh (SP's state, the kinematics of that state,
  the dynamics no older than ``wm.stale_after_periods`` of their period) and that SP reports no fault;
  computes τ_act with the configured servo algorithm or holds safely, publishes ``td.command`` (to the
  arm and back to the WM) and appends the servo sample to ``hist.servo``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nasrem.errors import ConfigError
from nasrem.gds.status import Status
from nasrem.gds.views import FieldViews, LatestValue
from nasrem.initial import coordinate_system, initial_configuration, make_trajectory
from nasrem.records import CZ_KINDS, OP_ALGORITHMS
from nasrem.requests import RequestInbox
from nasrem.runtime.node import Node, NodeContext
from nasrem.td.executor import ALGORITHM_IDS, HoldReason, Mode, ServoExecutor, ServoInputs
from nasrem.td.planner import CartesianTrajectory, JointTrajectory
from nasrem.wm.dynamics import FrictionModel
from nasrem.wm.representations import so3_exp, so3_log
from nasrem.wm.robot import Robot


class ServoTaskDecompositionNode(Node):
    name = "executor"

    def configure(self, ctx: NodeContext) -> None:
        self.realtime = ctx.clock.kind == "realtime"  # publish with the wall-clock time, else sim time
        cfg: dict[str, Any] = ctx.config
        self.cfg = cfg
        robot = Robot.load(cfg["robot"])
        self.dof = n = robot.dof
        self.dt = ctx.schedule.period_ns * 1e-9
        td = cfg["td"]
        q0 = initial_configuration(cfg, robot)
        posture = np.array(td["posture"], dtype=float) if td["posture"] is not None else q0
        self.executor = ServoExecutor(
            n,
            td["servo_algorithm"],
            td["gains"],
            robot.torque_limits,
            td["hold"]["kv"],
            posture,
            self.dt,
            blend_s=td["switch_blend_s"],
        )
        self.robot = robot
        # Friction is compensated at the *planned* velocity (J_inv ẋ_d for Cartesian set points): with
        # the sign of a measured velocity the Coulomb term chatters near rest and at every reversal
        # (5x the RMS error on configs/puma.yaml, measured with nasrem.sim.closed_loop).
        self.friction_model = FrictionModel.of(robot)
        self._qd_friction = np.zeros(n)
        self.trajectory: JointTrajectory | CartesianTrajectory = make_trajectory(cfg)
        self.joint_space = isinstance(self.trajectory, JointTrajectory)
        self.inputs = ServoInputs(n)
        self.inputs.q_d[:] = q0
        # Freshness limits [ticks].
        stale = cfg["wm"]["stale_after_periods"]
        self.stale_state = max(1, math.ceil(stale))
        self.dyn_period_ticks = max(1, round(cfg["wm"]["dynamics"]["period_s"] / self.dt))
        self.stale_dynamics = math.ceil(stale * self.dyn_period_ticks)
        self.uses_avoidance = bool(cfg["obstacles"])
        # Records.
        g = ctx.gds
        self.state = LatestValue(g.reader("sp.joint_state"))
        self.kin = LatestValue(g.reader("wm.kinematics"))
        self.dyn = LatestValue(g.reader("wm.dynamics"))
        self.avd = LatestValue(g.reader("wm.avoidance"))
        self.op_params = LatestValue(g.reader("op.params"))
        self.op_setpoint = LatestValue(g.reader("op.setpoint"))
        self.inbox = RequestInbox(g, "td.ack")
        self.op_algorithm = OP_ALGORITHMS[cfg["operator"]["algorithm"]]
        self.shared_weight = cfg["operator"]["shared_weight"]
        self.task_rows = np.ones(6, dtype=bool)
        self._blend_R = np.eye(3)
        self.params_out = g.writer("td.params")
        self.setpoint_out = g.writer("td.setpoint")
        self.command_out = g.writer("td.command")
        self.hist = g.ring_writer("hist.servo")
        self.sample = self.hist.new_sample()
        # Field views made once: the cycle does no field look-ups.
        self._st = FieldViews(self.state.value)
        self._kin = FieldViews(self.kin.value)
        self._dyn = FieldViews(self.dyn.value)
        self._cmd = FieldViews(self.command_out.value)
        self._hist = FieldViews(self.sample)
        self._fill_params(cfg)
        self.params_out.publish(-1, Status.OK, ctx.clock.now_ns())
        self._plan(0)
        self.setpoint_out.publish(-1, Status.OK, ctx.clock.now_ns())
        self.last_src = -2
        self.op_rows = np.ones(6, dtype=bool)

    def _fill_params(self, cfg: dict[str, Any]) -> None:
        """``td.params`` (Servo_algorithm, C_z, the task rows the operator leaves to TD) from a config."""
        cz = coordinate_system(self.robot, cfg)
        self.cz = cz
        p = self.params_out.value
        p["algorithm"] = ALGORITHM_IDS[cfg["td"]["servo_algorithm"]]
        p["cz_kind"] = CZ_KINDS[cz.kind]
        p["T_w"][:] = cz.T_w
        p["T_ee"][:] = cz.T_ee
        p["space"] = 0 if self.joint_space else 1
        p["task_rows"][:] = self.task_rows

    # ---- job assignment (§2.4.1) ----------------------------------------------------------------
    def _job_assignment(self) -> None:
        """Teleoperation: the operator's set point replaces the planner's; shared: a blend of both by
        ``operator.shared_weight`` in the C_o directions R_o selects. Autonomous: the planner's."""
        if self.op_params.poll():
            op = self.op_params.value
            self.op_algorithm = int(op["op_algorithm"])
            self.shared_weight = float(op["shared_weight"])
            rows = np.diag(op["R_o"]) > 0.5
            # Teleoperation: TD's task is what the operator commands; the rest is the world model's
            # redundancy resolution (the null space of the selected rows).
            rows_now = rows if self.op_algorithm == OP_ALGORITHMS["teleoperation"] else np.ones(6, dtype=bool)
            if not np.array_equal(rows_now, self.task_rows):
                self.task_rows = rows_now
                self.params_out.value["task_rows"][:] = rows_now
                self.params_out.publish(self.last_src, Status.OK)
            self.op_rows = rows
        if self.op_algorithm == OP_ALGORITHMS["autonomous"]:
            return
        self.op_setpoint.poll()
        if not self.op_setpoint.published or not bool(self.op_setpoint.value["active"]):
            return
        o, x = self.op_setpoint.value, self.inputs
        w = 1.0 if self.op_algorithm == OP_ALGORITHMS["teleoperation"] else self.shared_weight
        if self.joint_space:
            x.q_d += w * (o["q_0"] - x.q_d)
            x.qd_d += w * (o["qd_0"] - x.qd_d)
            x.qdd_d += w * (o["qdd_0"] - x.qdd_d)
            return
        sel = self.op_rows.astype(float) * w
        x.T_d[:3, 3] += sel[:3] * (o["T_0"][:3, 3] - x.T_d[:3, 3])
        x.xd_d += sel * (o["xd_0"] - x.xd_d)
        x.xdd_d += sel * (o["xdd_0"] - x.xdd_d)
        if sel[3:].any():  # orientation: the fraction of the rotation from the planner's to the operator's
            w_rot = float(sel[3:].max())
            R_plan, R_op = x.T_d[:3, :3], o["T_0"][:3, :3]
            self._blend_R[:] = so3_exp(w_rot * so3_log(R_op @ R_plan.T)) @ R_plan
            x.T_d[:3, :3] = self._blend_R

    # ---- run-time changes -------------------------------------------------------------------------
    def _serve_request(self, tick: int) -> None:
        """``nasrem set td.*``: validate against the schema, apply, answer on ``td.ack``."""

        def apply(new: dict[str, Any], key: str, value: Any) -> str:
            if key.startswith("td.trajectory"):
                raise ConfigError(key, "the trajectory cannot change while running")
            td = new["td"]
            self.executor.set_algorithm(td["servo_algorithm"], td["gains"])
            if td["posture"] is not None:
                self.executor.posture[:] = td["posture"]
            self._fill_params(new)
            self.params_out.publish(tick, Status.OK)
            return f"{key} = {value!r} applied (bumpless over {td['switch_blend_s']} s)"

        self.cfg = self.inbox.serve(self.cfg, tick, apply)

    def _plan(self, tick: int) -> None:
        """Planning: the set point at the sample's time into ``td.setpoint`` and the executor's inputs."""
        traj, x, sp = self.trajectory, self.inputs, self.setpoint_out.value
        traj.sample(tick * self.dt)
        sp["tick"] = tick
        if isinstance(traj, JointTrajectory):
            x.q_d[:] = traj.pos
            x.qd_d[:] = traj.vel
            x.qdd_d[:] = traj.acc
            sp["jerk_d"][:] = traj.jerk
        else:
            x.T_d[:] = traj.T
            x.xd_d[:] = traj.twist
            x.xdd_d[:] = traj.accel
            sp["T_d"][:] = traj.T
            sp["xd_d"][:] = traj.twist
            sp["xdd_d"][:] = traj.accel
            sp["xjerk_d"][:] = traj.jerk
        sp["q_d"][:] = x.q_d
        sp["qd_d"][:] = x.qd_d
        sp["qdd_d"][:] = x.qdd_d

    def _hold_reason(self, src: int) -> HoldReason:
        if not (self.kin.published and self.dyn.published):
            return HoldReason.NO_DATA
        if self.state.meta.status == Status.ERROR or bool(self._st.fault):
            return HoldReason.SENSOR_FAULT
        if src - int(self._kin.src_tick) > self.stale_state:
            return HoldReason.STALE_KINEMATICS
        if src - int(self._dyn.src_tick) > self.stale_dynamics:
            return HoldReason.STALE_DYNAMICS
        if self.executor.algorithm == "operational_space" and not bool(self._dyn.opspace_valid):
            return HoldReason.STALE_DYNAMICS
        return HoldReason.NONE

    def cycle(self, tick: int, t_ns: int) -> None:
        self.state.poll()
        if not self.state.published:
            return
        st = self._st
        src = int(st.src_tick)
        if src == self.last_src:
            return  # no new sample since the last command
        self.last_src = src
        x = self.inputs
        x.q[:] = st.q
        x.qd[:] = st.qd
        if self.kin.poll():
            k = self._kin
            x.T[:] = k.T
            x.J[:] = k.J
            x.J_inv[:] = k.J_inv
            x.N_kin[:] = k.N
        if self.dyn.poll():  # every dynamics period: copy the terms only when they changed
            d = self._dyn
            x.A[:] = d.A
            x.C[:] = d.C
            x.g[:] = d.g
            x.tau_model[:] = d.tau_model
            x.Lambda[:] = d.Lambda
            x.mu[:] = d.mu
            x.p[:] = d.p
            x.N_T[:] = d.N_T
        if self.uses_avoidance and self.avd.poll():
            x.tau_avd[:] = self.avd.value["tau_avd"]
        self._serve_request(tick)
        self._plan(src)
        self._job_assignment()
        if self.joint_space:
            self.friction_model.compute(x.qd_d, x.friction)
        else:
            np.matmul(x.J_inv, x.xd_d, out=self._qd_friction)
            self.friction_model.compute(self._qd_friction, x.friction)
        realtime_stamp = None if self.realtime else t_ns
        self.setpoint_out.publish(src, Status.OK, realtime_stamp)
        reason = self._hold_reason(src)
        e = self.executor
        tau = e.compute(x, reason)
        c = self._cmd
        c.tick[...] = tick
        c.src_tick[...] = src
        c.t_sample_ns[...] = st.t_sample_ns
        c.tau[:] = tau
        c.mode[...] = e.mode
        c.hold_reason[...] = e.hold_reason
        c.algorithm[...] = e.algorithm_id
        self.command_out.publish(src, Status.OK if e.mode == Mode.RUNNING else Status.STALE, realtime_stamp)
        self._record(src, tick)

    def _record(self, src: int, tick: int) -> None:
        x, e, h = self.inputs, self.executor, self._hist
        h.tick[...] = tick
        h.src_tick[...] = src
        h.q_d[:] = x.q_d
        h.qd_d[:] = x.qd_d
        h.q[:] = x.q
        h.qd[:] = x.qd
        h.tau[:] = e.tau
        h.tau_demand[:] = e.tau_demand
        h.tau_avd[:] = x.tau_avd
        h.mode[...] = e.mode
        h.hold_reason[...] = e.hold_reason
        h.x[:] = x.T[:3, 3]
        h.x_d[:] = x.T_d[:3, 3] if not self.joint_space else np.nan  # joint space: FK(q_d) offline
        h.e_x[:] = e.e_x
        dyn_src = int(self._dyn.src_tick) if self.dyn.published else None
        kin_src = int(self._kin.src_tick) if self.kin.published else None
        h.dynamics_age_ticks[...] = -1 if dyn_src is None else src - dyn_src
        h.kinematics_age_ticks[...] = -1 if kin_src is None else src - kin_src
        if kin_src is not None:
            h.manipulability[...] = self._kin.manipulability
            h.damping[...] = self._kin.damping
        self.hist.append(self.sample)
