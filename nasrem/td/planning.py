"""Planning (§2.4.2): the set point z_d, ż_d, z̈_d and jerk at the plan's own time, each servo cycle.

The plan's time follows the sample ticks but stops while the executor holds (:mod:`nasrem.td.plan_clock`):
the plan pauses with the arm and, on resume, continues from the held state, from the point of the path
nearest the arm ahead of where it paused, the set point blending back onto the path
(:mod:`nasrem.td.resume_blend`) while the plan's speed ramps up again. A gap in the executor's commands
longer than the drives' watchdog is taken as such a hold: the arm braked meanwhile.

The plan's time is in ``td.setpoint`` (``plan_time_s``, ``plan_rate``) every cycle; a restarted executor
reads it back (:func:`restore_plan_clock`) and starts paused there, so its first running cycle resumes
the plan from the measured state instead of jumping to where the run's clock is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nasrem.gds.views import FieldViews
from nasrem.runtime.node import NodeContext
from nasrem.td.executor import ServoInputs
from nasrem.td.plan_clock import PlanClock
from nasrem.td.plan_resume import PlanResume
from nasrem.td.planner import CartesianTrajectory, JointTrajectory
from nasrem.td.resume_blend import CartesianResumeBlend, JointResumeBlend


@dataclass
class RestoredPlan:
    """Where the plan stands when the executor starts (see :func:`restore_plan_clock`)."""

    clock: PlanClock
    #: The tick of the set point to publish before the first cycle.
    tick: int
    #: The last sample the plan ran at: a resume goes on no further along the plan than it would have
    #: gone since then without the hold.
    last_running_src: int
    #: The previous instance's record could not be read: pause at the first cycle's sample time.
    at_first_cycle: bool
    #: The previous instance's last q_d and td.progress (None: a fresh run, or unreadable).
    previous_q_d: np.ndarray
    previous_progress: np.ndarray | None
    #: ... and its last T_d (a Cartesian plan's set point, 4x4 in C_z).
    previous_pose: np.ndarray | None = None


def restore_plan_clock(ctx: NodeContext, dt: float, dim: int) -> RestoredPlan:
    """The plan's clock of a starting executor (``dim``: the plan's dimension, ``dt`` the period [s]).

    A fresh run (``td.setpoint`` never published): the plan's time is the run's, from tick 0. A
    restarted executor (the record survives in the run's segment): paused at the last published
    ``plan_time_s``, so the first running cycle resumes the plan from the measured state. If that
    record cannot be read (the previous instance was killed in the middle of publishing it), the plan
    pauses at the first cycle's sample time instead (the plan without its delays so far).
    """
    reader = ctx.reader("td.setpoint")
    prev = reader.new_value()
    meta = reader.read(prev)
    reader.close()
    progress_reader = ctx.reader("td.progress")
    progress_value = progress_reader.new_value()
    readable = progress_reader.read(progress_value).seq and meta.consistent and meta.seq
    progress = progress_value if readable else None
    progress_reader.close()
    q_d, T_d = prev["q_d"].copy(), prev["T_d"].copy()
    if meta.consistent and meta.seq == 0:
        return RestoredPlan(PlanClock(dt, dim), 0, 0, False, q_d, progress, T_d)
    if meta.consistent:
        s0, tick = float(prev["plan_time_s"]), int(prev["tick"])
        return RestoredPlan(PlanClock(dt, dim, s0=s0, paused=True), tick, tick, False, q_d, progress, T_d)
    return RestoredPlan(PlanClock(dt, dim, paused=True), -1, 0, True, q_d, progress, T_d)


class Planning:
    """The plan sampled at its own time into the executor's inputs and ``td.setpoint``'s views.

    Args:
        trajectory: the run's plan (joint or Cartesian).
        inputs: the executor's inputs (their set point is written).
        setpoint: views of ``td.setpoint``'s value.
        restored: where the plan stands at start (:func:`restore_plan_clock`).
        dt: the servo period [s].
        drive_timeout_ticks: the drives' watchdog [ticks] (``plant.command_timeout_cycles``).
    """

    def __init__(
        self,
        trajectory: JointTrajectory | CartesianTrajectory,
        inputs: ServoInputs,
        setpoint: FieldViews,
        restored: RestoredPlan,
        dt: float,
        drive_timeout_ticks: int,
    ) -> None:
        self.trajectory = trajectory
        self.inputs = inputs
        self.sp = setpoint
        self.clock = restored.clock
        self.dt = dt
        self.drive_timeout_ticks = drive_timeout_ticks
        self.resume = PlanResume(trajectory, inputs.q.size, dt)
        self.last_running_src = restored.last_running_src
        self._pause_at_first_cycle = restored.at_first_cycle
        self._ran = False  # whether this process has run the plan yet (the gap rule needs a last cycle)

    def first_cycle(self, src: int) -> None:
        """Restarted without a readable plan time: the plan pauses at sample ``src``'s time."""
        if self._pause_at_first_cycle:
            self._pause_at_first_cycle = False
            self.clock.hold_at(src * self.dt)
            self.last_running_src = src

    def step(self, tick: int, running: bool | None) -> None:
        """The set point at the plan's time for sample ``tick``. ``running``: the executor runs its control
        law this cycle (False: it holds, and the plan stands still; None: before the first cycle)."""
        traj, x, sp, pc = self.trajectory, self.inputs, self.sp, self.clock
        if running is None:
            pass
        elif not running:
            pc.pause()
        else:
            if not pc.paused and self._ran and tick - self.last_running_src > self.drive_timeout_ticks:
                # No command from us for longer than the drives' watchdog (the chain stalled, e.g. a
                # restart starving the CPUs): the arm braked meanwhile, as in a hold. Go on as after
                # one, from the measured state, instead of jumping to where the plan's clock got.
                pc.pause()
            if pc.paused:
                self.resume.start(tick, pc, self.last_running_src, x)
            pc.advance(tick)
            self.last_running_src = tick
            self._ran = True
        traj.sample(pc.s)
        sp.tick[...] = tick
        sp.plan_time_s[...] = pc.s
        sp.plan_rate[...] = pc.rate
        if isinstance(traj, JointTrajectory):
            pc.scale(traj.vel, traj.acc, traj.jerk)
            blend = self.resume.blend
            if blend.active:
                assert isinstance(blend, JointResumeBlend)
                blend.apply(tick, traj.pos, traj.vel, traj.acc, traj.jerk)
            x.q_d[:] = traj.pos
            x.qd_d[:] = traj.vel
            x.qdd_d[:] = traj.acc
            sp.jerk_d[:] = traj.jerk
        else:
            pc.scale(traj.twist, traj.accel, traj.jerk)
            blend = self.resume.blend
            if blend.active:
                assert isinstance(blend, CartesianResumeBlend)
                blend.apply(tick, traj.T, traj.twist, traj.accel, traj.jerk)
            x.T_d[:] = traj.T
            x.xd_d[:] = traj.twist
            x.xdd_d[:] = traj.accel
            sp.xjerk_d[:] = traj.jerk

    def publishable(self) -> None:
        """``td.setpoint``'s z_d, ż_d, z̈_d: the set point the executor tracks, after job assignment and
        the force task (so the dynamics support's τ_model is the operator's in teleoperation)."""
        sp, x = self.sp, self.inputs
        if not isinstance(self.trajectory, JointTrajectory):
            sp.T_d[:] = x.T_d
            sp.xd_d[:] = x.xd_d
            sp.xdd_d[:] = x.xdd_d
        sp.q_d[:] = x.q_d
        sp.qd_d[:] = x.qd_d
        sp.qdd_d[:] = x.qdd_d
