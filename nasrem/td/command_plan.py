"""The plan of a run that takes Level-2 commands (§2.2: in autonomous operation job assignment takes
its commands from Level 2): the configured joint plan, then each accepted command appended to it.

A command arrives as joint points (its first is where the plan then ends) with segment durations
(:mod:`nasrem.l2`, which validated them). It is appended after the last one, or at the plan's present
time when the plan already rests at its end, as quintic segments through the points
(:mod:`nasrem.td.planner`'s scheme: velocities at the inner points, at rest at both ends), so one
command follows the next without a step in position, velocity or acceleration. A command Level 2
lets blend in (``blend_in``: the one before asked to pass through its goal, and the join was checked)
that arrives before it would start joins the previous one without a stop: it starts before that
one ends and the two are superposed while both run (:class:`~nasrem.td.planner.Overlap`). The plan's time is the
executor's (:mod:`nasrem.td.plan_clock`), so a hold of the executor pauses the commands as it pauses
the configured plan, and a commanded hold (``brake``) slows it to rest along the path.

Sampling is allocation-free; appending a command builds its segments once (not in the steady cycle).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from typing import Any

import numpy as np

from nasrem.gds.views import LatestValue
from nasrem.interfaces.vocabulary import (
    HELD_ABORTING,
    HELD_HOLD,
    HELD_NONE,
    PLAN_COMMANDS,
    REFUSED_NOT_HYBRID_FORCE,
    REFUSED_START_MOVED,
    CommandKind,
    HoldReason,
)
from nasrem.td.planner import JointTrajectory, Overlap, _PiecewiseQuintic, blend_overlap_s, piece_peak_rates
from nasrem.td.pose_commands import CartesianCommandPlan, ForcePiece

#: How far [rad | m] a command's first point may be from the plan's end for it to be taken.
START_MATCH_TOLERANCE = 1e-9


class CommandPlan(JointTrajectory):
    """θ_d(s): the configured joint plan, then the commands appended to it (see the module docstring)."""

    def __init__(self, waypoints: Sequence[Sequence[float]], segment_s: Sequence[float], dwell_s: float = 0.0) -> None:
        super().__init__(waypoints, segment_s, dwell_s)
        self._pieces: list[_PiecewiseQuintic] = []
        self._starts: list[float] = []
        self.ids: list[int] = []
        self.end_time = float(self._pq.t_knots[-1])
        self.end = self._pq.points[-1].copy()
        #: The blend after command i (append order), where the next was blended in.
        self._blends: dict[int, Overlap] = {}

    @property
    def commands(self) -> int:
        return len(self._pieces)

    def piece_times(self, i: int) -> tuple[float, float]:
        """Plan time [s] at which command ``i`` (in append order) starts and ends."""
        k = self._pieces[i].t_knots
        return float(k[0]), float(k[-1])

    def append(
        self, command_id: int, points: np.ndarray, durations: np.ndarray, s_now: float, blend_in: bool = False
    ) -> float:
        """Append a command (``points[0]`` must be :attr:`end`) at plan time ``s_now`` [s]; returns the
        plan time it starts at. ``blend_in``: joined to the command before without a stop if the plan
        has not reached that blend's window yet (:meth:`blended_after` then says so)."""
        points, durations = np.array(points, dtype=float), np.array(durations, dtype=float)
        t0 = max(s_now, self.end_time)
        before = self._pieces[-1] if self._pieces and self.ids[-1] != 0 else None
        overlap = None
        if blend_in and before is not None and len(durations):
            t_blend = self.end_time - blend_overlap_s(before, durations)
            if s_now < t_blend:
                t0 = t_blend
                overlap = len(self._pieces) - 1
        piece = _PiecewiseQuintic(points, durations, t0)
        if overlap is not None:
            assert before is not None
            self._blends[overlap] = Overlap(before, piece)
        self._pieces.append(piece)
        self._starts.append(t0)
        self.ids.append(command_id)
        self.end_time = float(piece.t_knots[-1])
        self.end[:] = piece.points[-1]
        return t0

    def take(self, command_id: int, v: Any, s_now: float) -> bool:
        """``l2.command`` value ``v`` (joint points) appended at plan time ``s_now``; False (not taken)
        when its first point is not where the plan ends, or it is no joint motion."""
        m = int(v["n_points"])
        points = v["points"][:m]
        if int(v["kind"]) == CommandKind.FORCE or np.abs(points[0] - self.end).max() > START_MATCH_TOLERANCE:
            return False
        self.append(command_id, points, v["durations"][: m - 1], s_now, bool(v["blend_in"]))
        return True

    def goal_error(self, i: int, q: np.ndarray) -> float:
        """The arm's largest joint distance [rad | m] from command ``i``'s goal."""
        return float(np.abs(q - self._pieces[i].points[-1]).max())

    def force_piece(self, i: int) -> ForcePiece | None:
        """A joint plan has no force segments."""
        return None

    def last_peak_rates(self, per_segment: int) -> tuple[np.ndarray, np.ndarray]:
        """Per joint the peak |velocity| and |acceleration| of the last appended command, and of its
        overlap with the one before if it was blended in (a hold there stops from those rates)."""
        v, a = piece_peak_rates(self._pieces[-1], per_segment)
        overlap = self._blends.get(len(self._pieces) - 2)
        if overlap is not None:
            ov, oa = piece_peak_rates(overlap, per_segment)
            v, a = np.maximum(v, ov), np.maximum(a, oa)
        return v, a

    def blended_after(self, i: int) -> Overlap | None:
        """The blend that joins command ``i`` (append order) to the next, if it was blended in."""
        return self._blends.get(i)

    def end_of(self, i: int) -> np.ndarray:
        """The goal of command ``i`` (append order)."""
        return self._pieces[i].points[-1]

    def cut(self, s: float, here: np.ndarray | None = None) -> None:
        """Drop every command from plan time ``s`` on and rest at the plan's position there (an abort,
        once the plan clock has brought the set point to rest at ``s``), or at ``here``."""
        if here is None:
            self.sample(s)
            here = self.pos.copy()
        self._pieces.clear()
        self._starts.clear()
        self.ids.clear()
        self._blends.clear()
        rest = _PiecewiseQuintic(np.vstack([here, here]), np.array([1e-3]), s)
        self._pieces.append(rest)
        self._starts.append(s)
        self.ids.append(0)
        self.end_time = s
        self.end[:] = here

    def sample(self, t: float) -> None:
        if not self._starts or t < self._starts[0]:
            self._pq.eval(t, self.pos, self.vel, self.acc, self.jerk)
            return
        i = bisect.bisect_right(self._starts, t) - 1
        piece: _PiecewiseQuintic | Overlap = self._pieces[i]
        if self._blends:  # command i started while command i - 1 still ran: their sum
            overlap = self._blends.get(i - 1)
            if overlap is not None and t < overlap.t_knots[-1]:
                piece = overlap
        piece.eval(t, self.pos, self.vel, self.acc, self.jerk)

    def positions(self, t: np.ndarray) -> np.ndarray:
        out = self._pq.positions(t)
        for t0, piece in zip(self._starts, self._pieces, strict=True):
            later = t >= t0
            if later.any():
                out[later] = piece.positions(t[later])
        for blend in self._blends.values():
            inside = (t >= blend.t_knots[0]) & (t < blend.t_knots[-1])
            if inside.any():
                out[inside] = blend.positions(t[inside])
        return out


#: A command is done when the plan is at its goal and the arm within this of it [rad | m] ...
DONE_TOLERANCE = 2e-3
#: ... or this long [s] after the plan reached the goal (the message then gives the error).
DONE_SETTLE_S = 0.5


def stop_ramp_ticks(peak_v: np.ndarray, peak_a: np.ndarray, period_s: float) -> int:
    """Ticks of a controlled stop from a plan with these peak rates: the smoothstep's s̈ = 1.875 / T adds
    at most the plan's own peak acceleration (T = 1.875 max(v / a)), at least 50 ms."""
    ratio = np.divide(peak_v, peak_a, out=np.zeros_like(peak_v), where=peak_a > 0)
    return max(round(0.05 / period_s), int(np.ceil(1.875 * float(ratio.max(initial=0.0)) / period_s)))


class CommandFollower:
    """The executor's side of the Level-2 command interface: it takes ``l2.command`` into the plan,
    carries out holds, resumes and aborts with the plan clock, and reports on ``td.progress`` which
    command the plan is in and which are done, aborted or refused.

    A force segment (a Cartesian plan's, :mod:`nasrem.td.pose_commands`) is handed to the executor's
    force task when the plan reaches it (:attr:`starting_force`); the executor says when the task ended
    (:meth:`force_ended`), and a safety event is reported on ``td.progress.failed_*``.

    Args:
        plan: the run's plan (joint, :class:`CommandPlan`; or Cartesian, ``CartesianCommandPlan``).
        command: the ``l2.command`` reader; progress: the ``td.progress`` writer.
        period_s: the servo period [s]; log: the ``hist.l2_command`` ring writer (None: not logged).
    """

    def __init__(
        self,
        plan: CommandPlan | CartesianCommandPlan,
        command: Any,
        progress: Any,
        period_s: float,
        stop_ticks: int,
        log: Any = None,
    ) -> None:
        self.plan = plan
        self._log = log  # a ring of each command taken, with its tick (a recording replays them)
        self._log_entry: Any = log.new_sample() if log is not None else None
        self.dt = period_s
        # What the record held before this process started is not taken again (see restore).
        self._command = LatestValue(command, skip_current=True)
        self._progress = progress
        self._p = progress.value
        self._next = 0  # the next command (append order) not yet done
        self._done_since = -1.0  # plan time at which the plan reached the next command's goal
        self._abort_pending = False
        self.stop_ticks = stop_ticks  # the current controlled-stop ramp (the run.stop one follows it)
        self._ramps: list[int] = []
        #: Force segments may be taken (the law is hybrid_force; the executor keeps this current).
        self.force_allowed = False
        #: The force segment the plan has just reached, for the executor to start (then None again).
        self.starting_force: ForcePiece | None = None
        self._end_field = "plan_end_T" if plan.end.shape == (4, 4) else "plan_end_q"
        self._write_end()

    def _write_end(self) -> None:
        self._p[self._end_field][:] = self.plan.end
        self._p["plan_end_s"] = self.plan.end_time

    def restore(self, previous: np.ndarray, last_set_point: np.ndarray | None, s: float) -> None:
        """A restarted executor: the last progress of its predecessor. Its commands are lost with it
        (counted as aborted) and the plan rests at the last set point (q_d of a joint plan, T_d of a
        Cartesian one) from plan time ``s`` on, where the arm is, instead of going back to the
        configured plan; a command it never saw is taken now."""
        for f in ("seen_id", "taken_id", "done_id", "rejected_id", "failed_id", "failed_reason", "latched"):
            self._p[f] = previous[f]
        if int(previous["taken_id"]) > int(previous["done_id"]):
            self._p["aborted_to"] = previous["taken_id"]
        if int(previous["taken_id"]) > 0:
            self.plan.cut(s, None if last_set_point is None else np.array(last_set_point, dtype=float))
            self._next = self.plan.commands
            self._ramps = [0]
            self._write_end()
        current = self._command.reader.new_value()
        self._command.reader.read(current)
        if int(current["command_id"]) > int(previous["seen_id"]):
            self._command.rewind()

    def publish(self, tick: int) -> None:
        self._p["tick"] = tick
        self._progress.publish(tick, 0)

    def take(self, src: int, pc: Any) -> None:
        """A new ``l2.command``, if any, into the plan (at sample ``src``, plan clock ``pc``)."""
        if not self._command.poll():
            return
        v, p, plan = self._command.value, self._p, self.plan
        if self._log is not None:
            e = self._log_entry
            e["tick"] = src
            e["value"] = v
            self._log.append(e)
        cid, kind = int(v["command_id"]), int(v["kind"])
        if kind in PLAN_COMMANDS:
            if kind == CommandKind.FORCE and not self.force_allowed:
                p["rejected_id"], p["rejected_reason"] = cid, REFUSED_NOT_HYBRID_FORCE
            elif self._abort_pending or not plan.take(cid, v, pc.s):
                p["rejected_id"], p["rejected_reason"] = cid, REFUSED_START_MOVED  # moved since validated
            else:
                ramp = stop_ramp_ticks(*plan.last_peak_rates(100), self.dt)
                self._ramps.append(ramp)
                self.stop_ticks = max(self.stop_ticks, ramp)
                p["taken_id"] = cid
        elif kind == CommandKind.HOLD:
            pc.brake(src, self.stop_ticks)
            p["held"] = HELD_HOLD
        elif kind == CommandKind.RESUME:
            pc.release(src, self.stop_ticks)
            p["held"] = HELD_NONE
        elif kind == CommandKind.ABORT:
            pc.brake(src, self.stop_ticks)
            self._abort_pending = True
            p["held"] = HELD_ABORTING
        p["seen_id"] = cid
        self._write_end()
        self.publish(src)

    def force_ended(self, src: int, T_end: np.ndarray, s: float, reason: HoldReason, latched: bool) -> None:
        """The force segment under way ended at plan time ``s`` with the tool at ``T_end`` (4x4): done
        (``reason`` NONE; :meth:`follow` then reports it), or on a safety event (reported here as failed;
        ``latched``: it holds the arm for good)."""
        assert isinstance(self.plan, CartesianCommandPlan)  # (a joint plan takes no force segment)
        self.plan.finish_force(self._next, T_end, s)
        self._write_end()
        if reason != HoldReason.NONE:
            p = self._p
            p["failed_id"] = self.plan.ids[self._next]
            p["failed_reason"] = int(reason)
            p["latched"] = latched
            p["active_id"] = 0
            self._next += 1
            self._done_since = -1.0
        self.publish(src)

    def follow(self, src: int, pc: Any, measured: np.ndarray) -> None:
        """After planning sample ``src``: which command the plan is in, which are done; an abort's end.
        ``measured``: the arm's joint positions (a joint plan) or the tool's pose in C_z (a Cartesian one)."""
        plan, p = self.plan, self._p
        if self._abort_pending:
            if not pc.braked:
                return
            plan.cut(pc.s)
            self._abort_pending = False
            self._next = plan.commands
            self._ramps = [0]
            p["aborted_to"] = p["taken_id"]
            p["active_id"] = 0
            p["held"] = HELD_NONE
            pc.release(src, 1)
            self._write_end()
            self.publish(src)
            return
        if self._next >= plan.commands:
            return
        t0, t1 = plan.piece_times(self._next)
        s = pc.s
        cid = plan.ids[self._next]
        if s >= t0 and int(p["active_id"]) != cid:
            p["active_id"] = cid
            force = plan.force_piece(self._next)
            if force is not None and not force.started:
                force.started = True
                self.starting_force = force
            self.publish(src)
        if s < t1:
            return
        if self._done_since < 0.0:
            self._done_since = s
        err = plan.goal_error(self._next, measured)
        passed = plan.blended_after(self._next) is not None  # blended through: done as the plan passes it
        if passed or err <= DONE_TOLERANCE or s - self._done_since >= DONE_SETTLE_S:
            p["done_id"] = cid
            p["done_error"] = err
            p["active_id"] = 0
            self._next += 1
            self._done_since = -1.0
            if self._next < plan.commands:
                self.stop_ticks = max(self._ramps[self._next :], default=self.stop_ticks)
            self.publish(src)
