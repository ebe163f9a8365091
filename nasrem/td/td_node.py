"""The Servo Task Decomposition process (§2.4): job assignment, planning and the executor.

Each servo tick, triggered by SP's joint state (a joint-space law on a joint plan) or by the kinematics
support's publication for the newest sample (a Cartesian law or plan; :mod:`nasrem.nodeset`):

- **job assignment** (§2.4.1): with Op_algorithm ``autonomous`` the set points come from the planner;
  in teleoperation and shared control the operator's replace or join them (:mod:`nasrem.td.job_assignment`),
- **planning** (§2.4.2): the set point z_d, ż_d, z̈_d and jerk at the plan's own time, which stops while
  the executor holds and resumes from the held state (:mod:`nasrem.td.planning`), published on
  ``td.setpoint`` (the dynamics support computes τ_model from it). A run's length is not extended by its
  holds: the run ends at its duration with the plan that much less advanced,
- **executor** (§2.4.3): checks that its inputs are fresh (SP's state, the dynamics no older than
  ``wm.stale_after_periods`` of their period, and the kinematics of that state where the command uses
  them: a Cartesian law or plan, see :func:`nasrem.td.executor.uses_kinematics`) and that SP reports
  no fault;
  computes τ_act with the configured servo algorithm or holds safely, publishes ``td.command`` (to the
  arm and back to the WM) and appends the servo sample to ``hist.servo``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nasrem.config.nodes import ExecutorNodeConfig
from nasrem.config.sections import GainsConfig, RunSections, TDConfig
from nasrem.errors import ConfigError
from nasrem.gds.status import Status
from nasrem.gds.views import FieldCopies, FieldViews, LatestValue
from nasrem.initial import coordinate_system
from nasrem.interfaces.vocabulary import (
    ALGORITHM_IDS,
    CARTESIAN_ALGORITHMS,
    CZ_KINDS,
    POSITION_HOLDS,
    STOP_CONTROLLED,
    STOP_NONE,
    STOP_NOW,
    WRENCH_PHASES,
    ForcePhase,
    HoldReason,
    Mode,
    uses_kinematics,
)
from nasrem.requests import RequestInbox
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input
from nasrem.td.command_plan import CommandFollower, CommandPlan
from nasrem.td.executor import ServoExecutor, ServoInputs
from nasrem.td.force_task import (
    FRICTION_SMOOTHING_RAD_S,
    POSITION_FRICTION_SMOOTHING_RAD_S,
    ForceTask,
    ForceTaskParams,
)
from nasrem.td.job_assignment import JobAssignment
from nasrem.td.operator_force import OperatorForce
from nasrem.td.overload import OverloadLimits, OverloadSupervisor, law_delay_margin_s
from nasrem.td.plan_clock import controlled_stop_ticks
from nasrem.td.planner import JointTrajectory
from nasrem.td.planning import Planning, restore_plan_clock
from nasrem.td.pose_commands import CartesianCommandPlan, ForcePiece
from nasrem.td.torque_gains import check_static_error, start_inertia, torque_gains
from nasrem.wm.dynamics import FrictionModel
from nasrem.wm.robot import Robot

#: How far [rad or m] the arm may be from the configuration a support's terms were computed at for them
#: to serve in the first START_CYCLES cycles whatever their age (ServoTaskDecompositionNode._current_at_start).
START_TOLERANCE_RAD = 1e-3
START_CYCLES = 50


class ServoTaskDecompositionNode(Node):
    name = "executor"
    Config = ExecutorNodeConfig

    @classmethod
    def declare(cls, config: ExecutorNodeConfig) -> Ports:
        """SP's state of the tick; the kinematics of the tick where the command uses them (a Cartesian
        law or plan), else of the tick before (they then run after the chain); the slow supports' terms
        one tick after the state they came from, as in real time, where it never waits for them; the
        operator's parameters and set point of the tick in teleoperation and shared control (in
        autonomous operation of the tick before: the chain does not wait for the operator). It wakes on
        what it waits for first."""
        kin_first = uses_kinematics(config.td.servo_algorithm, config.td.cartesian_plan)
        operator_lag = 0 if config.operator.algorithm != "autonomous" else 1
        return Ports(
            inputs=[
                Input("sp.joint_state", 0),
                Input("wm.kinematics", 0 if kin_first else 1),
                Input("wm.dynamics", 1),
                Input("wm.avoidance", 1),
                Input("op.params", operator_lag),
                Input("op.setpoint", operator_lag),
            ],
            watches=["cmd.request", "run.stop", "l2.command"],
            outputs=[
                "td.params",
                "td.setpoint",
                "td.command",
                "td.ack",
                "td.progress",
                "hist.servo",
                "hist.l2_command",
            ],
            wake_on=["wm.kinematics" if kin_first else "sp.joint_state"],
            release_on_publish=["td.command", "td.setpoint"],
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: ExecutorNodeConfig = ctx.config
        robot = Robot.load(cfg.robot)
        self.dof = n = robot.dof
        self.dt = ctx.schedule.period_ns * 1e-9
        td = cfg.td
        q0 = np.array(cfg.start_q, dtype=float)
        posture = np.array(td.posture, dtype=float) if td.posture is not None else q0
        # The joints' inertia at the start: the torque-gain laws' default gains and their delay margin.
        self._inertia_q0 = start_inertia(robot, q0)
        self._q0 = q0
        self.executor = ServoExecutor(
            n,
            td.servo_algorithm,
            self._gains(td),
            robot.torque_limits,
            np.asarray(td.hold.kv, dtype=float),
            posture,
            self.dt,
            blend_s=td.switch_blend_s,
        )
        self.robot = robot
        # The latency supervisor: the chain's misses and the age of the state each command comes from.
        self.clock = ctx.clock
        self.overload, self.drive_timeout_ticks = cfg.servo.overload, cfg.plant.command_timeout_cycles
        self.supervisor = OverloadSupervisor(self._overload_limits(td))
        # Friction is compensated at the *planned* velocity (J_inv ẋ_d for Cartesian set points): with
        # the sign of a measured velocity the Coulomb term chatters near rest and at every reversal. A
        # Cartesian law's planned joint rates come through the measured J_inv, so a joint the set point
        # leaves at rest gets a rate of ±ε: its Coulomb term fades in through zero speed over
        # POSITION_FRICTION_SMOOTHING_RAD_S instead of flipping with ε; while hybrid_force presses, over
        # FRICTION_SMOOTHING_RAD_S (nasrem.td.force_task says why).
        smoothing = POSITION_FRICTION_SMOOTHING_RAD_S if td.servo_algorithm in CARTESIAN_ALGORITHMS else 0.0
        self.friction_model = FrictionModel.of(robot, smoothing)
        self.friction_pressing = FrictionModel.of(robot, FRICTION_SMOOTHING_RAD_S)
        self._qd_friction = np.zeros(n)
        # The plan takes Level-2 commands after its configured part: joint motions on a joint plan
        # (nasrem.td.command_plan), pose lines and force segments on a Cartesian one (nasrem.td.pose_commands).
        traj = td.trajectory
        self.trajectory: CommandPlan | CartesianCommandPlan = (
            CommandPlan(traj.waypoints, traj.segment_s, traj.dwell_s)
            if traj.space == "joint"
            else CartesianCommandPlan(traj.waypoints, traj.segment_s, traj.dwell_s)
        )
        self.joint_space = isinstance(self.trajectory, JointTrajectory)
        # Whether the kinematics' age is a reason to hold (the algorithm can change while running).
        self.needs_kinematics = uses_kinematics(td.servo_algorithm, not self.joint_space)
        self.inputs = ServoInputs(n)
        self.inputs.q_d[:] = q0
        # hybrid_force: the force task (approach, press, slide, release, retract after the plan's end) in
        # autonomous operation and shared control; in teleoperation the operator's press force decides
        # (nasrem.td.operator_force). operator.algorithm is fixed in such a run (the operator node says so).
        # With td.force.after_plan false only Level-2 force segments start one (each its own task).
        self.force_task: ForceTask | OperatorForce | None = None
        self._force_config = td.force
        self._segment_task = False  # force_task is a Level-2 force segment's, not yet reported ended
        if td.servo_algorithm == "hybrid_force" and td.force.after_plan:
            params = ForceTaskParams.from_config(td.force)
            teleop = cfg.operator.algorithm == "teleoperation"
            self.force_task = OperatorForce(params, self.dt) if teleop else ForceTask(params, self.dt)
            self.inputs.force_direction[:] = params.direction
        self._wrench_valid = False
        self._state_age_ns = 0  # the age [ns] of the sample of this cycle when it was judged
        self._cycles = 0  # cycles computed so far (the start-up rule of _current_at_start)
        # Freshness limits [ticks].
        stale = cfg.wm.stale_after_periods
        self.stale_state = max(1, math.ceil(stale))
        self.dyn_period_ticks = max(1, round(cfg.wm.dynamics.period_s / self.dt))
        # (self.drive_timeout_ticks: the drives' watchdog; a gap in our commands longer than this and the
        # arm braked meanwhile.)
        self.stale_dynamics = math.ceil(stale * self.dyn_period_ticks)
        self.uses_avoidance = bool(cfg.obstacles)
        # Records.
        g = ctx
        self.state = LatestValue(g.reader("sp.joint_state"))
        self.kin = LatestValue(g.reader("wm.kinematics"))
        self.dyn = LatestValue(g.reader("wm.dynamics"))
        self.avd = LatestValue(g.reader("wm.avoidance"))
        self.op_params = LatestValue(g.reader("op.params"))
        self.op_setpoint = LatestValue(g.reader("op.setpoint"))
        self.inbox = RequestInbox(g, "td.ack", cfg.document)
        self.jobs = JobAssignment(
            self.op_params, self.op_setpoint, cfg.operator, self.inputs, self.joint_space, robot, cfg.wm.kinematics
        )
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
        self._sp = FieldViews(self.setpoint_out.value)
        self._hist = FieldViews(self.sample)
        # Sub-array views made once too (slicing builds a new array object each time).
        self._x_meas = self.inputs.T[:3, 3]
        self._x_plan = self.inputs.T_d[:3, 3]
        self._hist.x_d[:] = np.nan  # joint space: FK(q_d) offline; a Cartesian plan writes it every cycle
        # The copies every cycle makes between the same arrays, as byte copies (nasrem.gds.views).
        x, st, k, d, h, e = self.inputs, self._st, self._kin, self._dyn, self._hist, self.executor
        self._state_copies = FieldCopies([(x.q, st.q), (x.qd, st.qd)])
        self._kinematics_copies = FieldCopies([(x.T, k.T), (x.wrench, k.wrench)])
        self._task_copies = FieldCopies([(x.J, k.J), (x.J_inv, k.J_inv), (x.N_kin, k.N)])
        self._dynamics_copies = FieldCopies(
            [(getattr(x, f), getattr(d, f)) for f in ("A", "C", "g", "tau_model", "Lambda", "mu", "p", "N_T")]
        )
        from_inputs = [(getattr(h, f), getattr(x, f)) for f in ("q_d", "qd_d", "q", "qd", "tau_avd", "f_d")]
        from_executor = [(getattr(h, f), getattr(e, f)) for f in ("tau", "tau_demand", "e_x")]
        self._hist_copies = FieldCopies(from_inputs + from_executor)
        # A request on cmd.request is looked for only when its sequence moved (see _serve_request).
        self._requests = self.inbox.requests.reader
        self._requests_seq = -1
        # Stopping on purpose (run.stop): looked at only when its sequence moves.
        self._stop_requests = g.reader("run.stop")
        self._stop_seq = 0
        self._stop_value = self._stop_requests.new_value()
        self.stop_kind = STOP_NONE
        self._stop_ramp_ticks = controlled_stop_ticks(self.trajectory, self.dt)
        self._fill_params(td)
        self.params_out.publish(-1, Status.OK)
        restored = restore_plan_clock(ctx, self.dt, n if self.joint_space else 6)
        self.planning = Planning(self.trajectory, self.inputs, self._sp, restored, self.dt, self.drive_timeout_ticks)
        self.plan_clock, restored_tick = restored.clock, restored.tick
        self.commands = CommandFollower(
            self.trajectory,
            g.reader("l2.command"),
            g.writer("td.progress"),
            self.dt,
            self._stop_ramp_ticks,
            log=g.ring_writer("hist.l2_command"),
        )
        self.commands.force_allowed = td.servo_algorithm == "hybrid_force"
        if restored.previous_progress is not None:
            last = restored.previous_q_d if self.joint_space else restored.previous_pose
            self.commands.restore(restored.previous_progress, last, self.plan_clock.s)
        self.commands.publish(restored_tick)
        self.planning.step(restored_tick, running=None)
        self.planning.publishable()
        self.setpoint_out.publish(restored_tick, Status.OK)
        self.last_src = -2

    def _gains(self, td: TDConfig) -> GainsConfig:
        return torque_gains(td.gains, self._inertia_q0)

    def _overload_limits(self, td: TDConfig) -> OverloadLimits:
        """The latency supervisor's limits under ``td``'s law (the state-age limit follows its gains)."""
        margin = law_delay_margin_s(td.servo_algorithm, self._gains(td), self._inertia_q0)
        return OverloadLimits.from_config(self.overload, self.drive_timeout_ticks, self.dt, margin)

    def _poll_stop(self, src: int) -> None:
        """A stop request (run.stop) from the supervisor: a controlled one ramps the plan to rest (in
        teleoperation and shared control, where the operator drives the set point, it holds at once),
        ``now`` holds at once. A later ``now`` overrides a controlled stop under way."""
        seq = self._stop_requests.seq()
        if seq == self._stop_seq or seq & 1:
            return
        meta = self._stop_requests.read(self._stop_value)
        if not meta.consistent:
            return
        self._stop_seq = meta.seq
        kind = int(self._stop_value["kind"])
        if kind <= self.stop_kind:
            return
        self.stop_kind = kind
        if kind == STOP_CONTROLLED and self.jobs.autonomous:
            ramp = max(self._stop_ramp_ticks, self.commands.stop_ticks)
            self.plan_clock.stop(src, ramp)
        elif kind in (STOP_CONTROLLED, STOP_NOW):
            self.plan_clock.pause()
            self.plan_clock.stop(src, 1)  # paused: stopped at once

    def _fill_params(self, td: TDConfig) -> None:
        """``td.params`` (Servo_algorithm, C_z, the task rows the operator leaves to TD) from ``td``."""
        cz = coordinate_system(self.robot, td.C_z)
        self.jobs.set_cz(cz)
        p = self.params_out.value
        p["algorithm"] = ALGORITHM_IDS[td.servo_algorithm]
        p["cz_kind"] = CZ_KINDS[cz.kind]
        p["T_w"][:] = cz.T_w
        p["T_ee"][:] = cz.T_ee
        p["space"] = 0 if self.joint_space else 1
        p["task_rows"][:] = self.jobs.task_rows

    # ---- job assignment (§2.4.1) ----------------------------------------------------------------
    def _job_assignment(self, blend: bool = True) -> None:
        """The operator's parameters as they change (a change of TD's task rows is published on
        ``td.params``), then, with ``blend``, the operator's share of the set point (nasrem.td.job_assignment)."""
        if self.jobs.take_parameters():
            self.params_out.value["task_rows"][:] = self.jobs.task_rows
            self.params_out.publish(self.last_src, Status.OK)
        if blend:
            self.jobs.assign(self.force_task)

    # ---- run-time changes -------------------------------------------------------------------------
    def _serve_request(self, tick: int) -> None:
        """``nasrem set td.*``: validate against the schema, apply, answer on ``td.ack``. Nothing to do
        (and no closure to build) while ``cmd.request``'s sequence stands still: the inbox reads it
        when it moves, so an odd (being written) sequence is retried once it changes again."""
        seq = self._requests.seq()
        if seq == self._requests_seq:
            return
        self._requests_seq = seq

        def apply(new: RunSections, key: str, value: Any) -> str:
            if key.startswith("td.trajectory"):
                raise ConfigError(key, "the trajectory cannot change while running")
            task = self.force_task
            if key.startswith("td.force"):
                raise ConfigError(key, "the force task cannot change while running")
            td = new.td
            if task is not None and task.active and td.servo_algorithm != self.executor.algorithm:
                raise ConfigError(key, f"the force task is under way ({task.phase.name.lower()}): no switch of law now")
            check_static_error(self.robot, td, new.goals, self._q0)
            self.executor.set_algorithm(td.servo_algorithm, self._gains(td))
            self.commands.force_allowed = td.servo_algorithm == "hybrid_force"
            self.needs_kinematics = uses_kinematics(td.servo_algorithm, not self.joint_space)
            if self.kin.published:  # this cycle's control may need the terms the last copy skipped
                self._copy_kinematics()
            if td.posture is not None:
                self.executor.posture[:] = td.posture
            self.supervisor.limits = self._overload_limits(td)  # the state-age limit follows the law
            self._fill_params(td)
            self.params_out.publish(tick, Status.OK)
            return f"{key} = {value!r} applied (bumpless over {td.switch_blend_s} s)"

        self.inbox.serve(tick, apply)

    def _copy_kinematics(self) -> None:
        """The kinematics record's terms into the executor's inputs: T always (``hist.servo``'s x), the
        Jacobian, its inverse and null-space projector only where the command uses them."""
        self._kinematics_copies.copy()  # T, wrench
        self._wrench_valid = bool(self._kin.wrench_valid)
        if self.needs_kinematics:
            self._task_copies.copy()  # J, J_inv, N

    def _current_at_start(self, q_terms: np.ndarray) -> bool:
        """In the first ``START_CYCLES`` cycles, a support's terms computed at a configuration the arm is
        still in (within ``START_TOLERANCE_RAD``: the drives are off before the first command and it sags
        by about 1e-4 rad in 5 ms) are current whatever their age: they are the terms of this state. In a
        real-time start the first samples come before the supports' first cycles are warm, and holding
        for them was a hold before the first motion."""
        if self._cycles >= START_CYCLES:
            return False
        return bool(np.abs(np.asarray(q_terms) - self.inputs.q).max() <= START_TOLERANCE_RAD)

    def _hold_reason(self, src: int) -> HoldReason:
        """Why the executor holds for sample ``src`` (NONE: it runs its control law). The kinematics'
        absence or age counts only where the command depends on them (``needs_kinematics``, see
        :func:`~nasrem.td.executor.uses_kinematics`): a joint-space law runs on with older ones, which
        then only make ``hist.servo``'s x and manipulability older (``kinematics_age_ticks`` says how)."""
        kin = self.needs_kinematics
        if not self.dyn.published or (kin and not self.kin.published):
            return HoldReason.NO_DATA
        if self.state.meta.status == Status.ERROR or bool(self._st.fault):
            return HoldReason.SENSOR_FAULT
        if kin and src - int(self._kin.src_tick) > self.stale_state and not self._current_at_start(self._kin.q):
            return HoldReason.STALE_KINEMATICS
        if src - int(self._dyn.src_tick) > self.stale_dynamics and not self._current_at_start(self._dyn.q):
            return HoldReason.STALE_DYNAMICS
        if self.executor.algorithm in ("operational_space", "hybrid_force") and not bool(self._dyn.opspace_valid):
            return HoldReason.STALE_DYNAMICS
        return HoldReason.NONE

    def _force_task(self, reason: HoldReason) -> HoldReason:
        """The force task's set points for this cycle, and the hold reason with its safety events: a hold
        for another reason pauses it (and ends it when it lasts longer than ``td.force.max_pause_s``)."""
        task, x = self.force_task, self.inputs
        assert task is not None
        if reason != HoldReason.NONE:
            task.held(reason)
            x.force_controlled = False
            return reason
        if task.phase == ForcePhase.NONE and self.executor.algorithm != "hybrid_force":
            return reason  # switched away from hybrid_force before the task began: it does not begin
        f_operator = self.jobs.operator_press(task.p.direction)
        if isinstance(task, OperatorForce):
            reason = task.step(f_operator or 0.0, x.T, x.wrench, self._wrench_valid, x.T_d, x.xd_d, x.xdd_d)
        else:
            plan_done = self._segment_task or self.plan_clock.s >= self.trajectory.duration_s
            reason = task.step(
                plan_done,
                x.T,
                x.wrench,
                self._wrench_valid,
                x.T_d,
                x.xd_d,
                x.xdd_d,
                f_operator,
                self.jobs.shared_weight,
            )
        x.force_controlled = task.force_controlled and reason == HoldReason.NONE
        x.f_d[:] = task.f_d
        if self._segment_task and task.phase in (ForcePhase.DONE, ForcePhase.ABORTED):
            self._end_segment(task)
        return reason

    def _start_segment(self, piece: ForcePiece) -> None:
        """The plan has reached Level-2 force segment ``piece``: its force task starts this cycle, from
        the plan's pose there (not in the steady cycle: the task is built once per segment)."""
        params = ForceTaskParams.from_segment(self._force_config, piece.segment)
        self.force_task = ForceTask(params, self.dt)
        self.inputs.force_direction[:] = params.direction
        self._segment_task = True

    def _end_segment(self, task: ForceTask | OperatorForce) -> None:
        """A Level-2 force segment's task ended: done (the plan rests where the retract left the tool),
        or on a safety event. A position hold (no contact, contact lost) leaves the plan resting at the
        pose where it happened, so the next command starts from there; any other (the force limit, a
        wrist fault, a long hold) keeps the task latched: the arm holds for good."""
        x = self.inputs
        self._segment_task = False
        reason = HoldReason.NONE if task.phase == ForcePhase.DONE else task.hold_reason
        held_pose = reason in POSITION_HOLDS
        latched = reason != HoldReason.NONE and not held_pose
        T_end = task.hold_pose if held_pose else x.T_d
        self.commands.force_ended(self.last_src, T_end.copy(), self.plan_clock.s, reason, latched)
        if latched:
            return
        self.force_task = None
        x.force_controlled = False
        x.f_d[:] = 0.0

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
        self._state_copies.copy()  # x.q, x.qd
        if self.kin.poll():
            self._copy_kinematics()
        if self.dyn.poll():  # every dynamics period: copy the terms only when they changed
            self._dynamics_copies.copy()  # A, C, g, tau_model, Lambda, mu, p, N_T
        if self.uses_avoidance and self.avd.poll():
            x.tau_avd[:] = self.avd.value["tau_avd"]
        self._serve_request(tick)
        self.planning.first_cycle(src)
        self._poll_stop(src)
        self.commands.take(src, self.plan_clock)
        reason = HoldReason.STOPPED if self.plan_clock.stopped else self._hold_reason(src)
        sup = self.supervisor
        self._state_age_ns = self._sample_age_ns(int(st.t_sample_ns))
        if sup.state_too_old(self._state_age_ns) and reason == HoldReason.NONE:
            reason = HoldReason.STALE_STATE  # never run the law on a state older than its margin allows
        elif sup.causes and reason == HoldReason.NONE:
            reason = HoldReason.OVERLOAD
        self.planning.step(src, running=reason == HoldReason.NONE)
        self.commands.follow(src, self.plan_clock, x.q if self.joint_space else x.T)
        piece = self.commands.starting_force
        if piece is not None:
            self.commands.starting_force = None
            self._start_segment(piece)
        if isinstance(self.force_task, ForceTask):  # the task's set point first, the operator's share on it
            reason = self._force_task(reason)
            self._job_assignment(blend=reason == HoldReason.NONE)  # (not over a hold's pose)
        else:  # the operator's pose first, then (teleoperation under hybrid_force) the force direction
            self._job_assignment()
            if self.force_task is not None:
                reason = self._force_task(reason)
        self.planning.publishable()
        if self.joint_space:
            self.friction_model.compute(x.qd_d, x.friction)
        else:
            np.matmul(x.J_inv, x.xd_d, out=self._qd_friction)
            friction = self.friction_pressing if x.force_controlled else self.friction_model
            friction.compute(self._qd_friction, x.friction)
        e = self.executor
        tau = e.compute(x, reason)
        self._cycles += 1
        c = self._cmd
        c.tick[...] = tick
        c.src_tick[...] = src
        c.t_sample_ns[...] = st.t_sample_ns
        c.tau[:] = tau
        c.mode[...] = e.mode
        c.hold_reason[...] = e.hold_reason
        c.overload[...] = sup.causes
        c.algorithm[...] = e.algorithm_id
        self.command_out.publish(src, Status.OK if e.mode == Mode.RUNNING else Status.STALE)
        command_age_ns = self._sample_age_ns(int(st.t_sample_ns))
        sup.commanded(int(st.sample), command_age_ns)
        self._sp.wrench_in_loop[...] = self._wrench_in_loop()
        self.setpoint_out.publish(src, Status.OK)  # after td.command, which the chain waits for
        self._record(src, tick, command_age_ns)

    def _sample_age_ns(self, t_sample_ns: int) -> int:
        """The age [ns] now of the arm's sample taken at ``t_sample_ns``, on the node's clock (the two
        wall-clock readings the executor's decisions depend on: a replay feeds the recorded ones)."""
        return self.clock.now_ns() - t_sample_ns

    def _wrench_in_loop(self) -> bool:
        """TD's feedback to World Modeling (§2.1): the force task reads the wrench this cycle (from its
        approach to its retract; force reflection to the operator until a safety event ends it)."""
        task = self.force_task
        if task is None:
            return False
        if isinstance(task, OperatorForce):
            return task.phase != ForcePhase.ABORTED
        return task.phase in WRENCH_PHASES

    def _record(self, src: int, tick: int, command_age_ns: int) -> None:
        x, e, h = self.inputs, self.executor, self._hist
        h.tick[...] = tick
        h.src_tick[...] = src
        self._hist_copies.copy()  # q_d, qd_d, q, qd, tau_avd, f_d; tau, tau_demand, e_x
        h.mode[...] = e.mode
        h.hold_reason[...] = e.hold_reason
        h.overload[...] = self.supervisor.causes
        h.command_age_ns[...] = command_age_ns
        h.state_age_ns[...] = self._state_age_ns
        if not self.joint_space:
            h.x_d[:] = self._x_plan  # joint space: NaN, set in configure
        h.wrench[:] = x.wrench if self._wrench_valid else np.nan
        h.force_phase[...] = self.force_task.phase if self.force_task is not None else 0
        h.dynamics_age_ticks[...] = src - int(self._dyn.src_tick) if self.dyn.published else -1
        if self.kin.published:
            k = self._kin
            h.x[:] = self._x_meas
            h.kinematics_age_ticks[...] = src - int(k.src_tick)
            h.manipulability[...] = k.manipulability
            h.damping[...] = k.damping
        else:  # a joint-space law may run before any kinematics
            h.x[:] = np.nan
            h.kinematics_age_ticks[...] = -1
        self.hist.append(self.sample)
