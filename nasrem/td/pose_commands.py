"""The plan of a Cartesian run that takes Level-2 commands: the configured tool-pose plan, then each
accepted command appended to it, in C_z (§2.2, §2.4.2).

Two kinds of command join a Cartesian plan (:mod:`nasrem.l2` validated both from where the plan then
ends):

- a **pose line** (``MOVE_POSE``): the tool's straight line from the plan's end to a goal pose, the
  position linear and the orientation about one world-fixed axis, both along the rest-to-rest quintic
  σ(τ) = 10τ³ - 15τ⁴ + 6τ⁵ in the command's duration: the same line Level 2 solved by inverse
  kinematics point by point and checked;
- a **force segment** (``FORCE``): hybrid_force's force task (:mod:`nasrem.td.force_task`: approach,
  press, slide, release, retract) from the plan's end, with the segment's values. Its length depends
  on where the surface is, so it ends when the task does (:meth:`CartesianCommandPlan.finish_force`),
  and the plan then rests at the pose the task left the tool at. While it runs the plan rests at the
  segment's start and the task writes the set point.

A command starts at the plan's end, or at the plan's present time when the plan already rests there;
the plan's time is the executor's (:mod:`nasrem.td.plan_clock`), so holds pause it. Sampling is
allocation-free; appending builds a piece once.

Poses are 4x4 in C_z, positions [m], angles [rad], times [s] of plan time.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from nasrem.interfaces.vocabulary import CommandKind
from nasrem.td.planner import QUINTIC_PEAK_ACCEL, QUINTIC_PEAK_SPEED, CartesianTrajectory, rest_to_rest
from nasrem.wm.representations import angle_axis_to_matrix, matrix_to_angle_axis

#: How far [m, rad] a command's start may be from the plan's end for it to be taken.
POSE_MATCH_TOLERANCE = 1e-6


class _Piece:
    """What a command adds to the plan: it starts at ``t_start`` and leaves the tool at ``T_end`` from
    ``t_end`` on [s]."""

    def __init__(self, command_id: int, t_start: float, t_end: float, T_end: np.ndarray) -> None:
        self.command_id = command_id
        self.t_start = t_start
        self.t_end = t_end
        self.T_end = np.array(T_end, dtype=float)

    def eval(self, t: float, T: np.ndarray, twist: np.ndarray, accel: np.ndarray, jerk: np.ndarray) -> None:
        """At rest at ``T_end`` (a line overrides this while it runs)."""
        T[:] = self.T_end
        twist[:] = 0.0
        accel[:] = 0.0
        jerk[:] = 0.0


class PoseLine(_Piece):
    """The straight line from ``T0`` to ``T1`` in ``duration_s`` from plan time ``t0``."""

    def __init__(self, command_id: int, T0: np.ndarray, T1: np.ndarray, duration_s: float, t0: float) -> None:
        super().__init__(command_id, t0, t0 + duration_s, T1)
        self.duration_s = duration_s
        self.p0 = np.array(T0[:3, 3], dtype=float)
        self.dp = np.array(T1[:3, 3], dtype=float) - self.p0
        self.R0 = np.array(T0[:3, :3], dtype=float)
        axis, angle = matrix_to_angle_axis(T1[:3, :3] @ self.R0.T)  # world axes
        self.axis, self.angle = np.array(axis, dtype=float), float(angle)
        self._R = np.eye(3)

    def peak_rates(self) -> tuple[np.ndarray, np.ndarray]:
        """[|v| m/s, |ω| rad/s] and [|v̇| m/s², |ω̇| rad/s²] at their peaks along the line."""
        T = self.duration_s
        d = np.array([float(np.linalg.norm(self.dp)), abs(self.angle)])
        return QUINTIC_PEAK_SPEED * d / T, QUINTIC_PEAK_ACCEL * d / (T * T)

    def eval(self, t: float, T: np.ndarray, twist: np.ndarray, accel: np.ndarray, jerk: np.ndarray) -> None:
        if t >= self.t_end:
            super().eval(t, T, twist, accel, jerk)
            return
        D = self.duration_s
        s, sd, sdd, sddd = rest_to_rest((t - self.t_start) / D)
        sd, sdd, sddd = sd / D, sdd / (D * D), sddd / (D * D * D)
        p = T[:3, 3]
        np.multiply(self.dp, s, out=p)
        p += self.p0
        angle_axis_to_matrix(self.axis, s * self.angle, out=self._R)
        np.matmul(self._R, self.R0, out=T[:3, :3])
        for out, rate in ((twist, sd), (accel, sdd), (jerk, sddd)):
            np.multiply(self.dp, rate, out=out[:3])
            np.multiply(self.axis, rate * self.angle, out=out[3:])


class ForcePiece(_Piece):
    """A force segment from ``T0`` at plan time ``t0``: it ends when its force task does
    (``t_end`` infinite until then), its values packed in ``segment`` (``l2.command.force``)."""

    def __init__(self, command_id: int, T0: np.ndarray, segment: np.ndarray, t0: float) -> None:
        super().__init__(command_id, t0, math.inf, T0)
        self.segment = np.array(segment, dtype=float)
        self.started = False  # its force task has been started


class CartesianCommandPlan(CartesianTrajectory):
    """z_d(s): the configured tool-pose plan, then the commands appended to it (the module docstring).

    After :meth:`sample`: ``T``, ``twist``, ``accel``, ``jerk`` as :class:`CartesianTrajectory`'s."""

    def __init__(self, waypoints: Sequence[Sequence[float]], segment_s: Sequence[float], dwell_s: float = 0.0) -> None:
        super().__init__(waypoints, segment_s, dwell_s)
        self.end_time = float(self.t_knots[-1])
        super().sample(self.end_time)
        self.end = self.T.copy()  # the pose the plan ends at once every taken command is done
        self._pieces: list[_Piece] = []
        self._starts: list[float] = []
        self.ids: list[int] = []

    @property
    def commands(self) -> int:
        return len(self._pieces)

    def piece_times(self, i: int) -> tuple[float, float]:
        """Plan time [s] at which command ``i`` (append order) starts and ends (a running force
        segment: infinite)."""
        p = self._pieces[i]
        return p.t_start, p.t_end

    def starts_at_end(self, T_start: np.ndarray) -> bool:
        """Whether a command validated from ``T_start`` starts where the plan now ends."""
        dp = float(np.abs(np.asarray(T_start)[:3, 3] - self.end[:3, 3]).max())
        dR = float(np.abs(np.asarray(T_start)[:3, :3] - self.end[:3, :3]).max())
        return max(dp, dR) <= POSE_MATCH_TOLERANCE

    def take(self, command_id: int, v: Any, s_now: float) -> bool:
        """``l2.command`` value ``v`` appended at plan time ``s_now`` (a MOVE_POSE line or a FORCE
        segment); False (not taken) when its start is not where the plan ends."""
        T_start = v["T_start"]
        if not self.starts_at_end(T_start):
            return False
        t0 = max(s_now, self.end_time)
        if int(v["kind"]) == CommandKind.FORCE:
            piece: _Piece = ForcePiece(command_id, self.end, v["force"], t0)
        else:
            piece = PoseLine(command_id, self.end, v["T_goal"], float(v["duration_s"]), t0)
        self._append(piece)
        return True

    def _append(self, piece: _Piece) -> None:
        self._pieces.append(piece)
        self._starts.append(piece.t_start)
        self.ids.append(piece.command_id)
        self.end_time = piece.t_end
        self.end[:] = piece.T_end

    def last_peak_rates(self, per_segment: int) -> tuple[np.ndarray, np.ndarray]:
        """The last command's peak rates (a force segment's moves are slow: none of its own)."""
        piece = self._pieces[-1]
        if isinstance(piece, PoseLine):
            return piece.peak_rates()
        return np.zeros(2), np.zeros(2)

    def blended_after(self, i: int) -> None:
        """Cartesian commands are not blended: each starts and ends at rest."""
        return None

    def end_of(self, i: int) -> np.ndarray:
        """Where command ``i`` (append order) leaves the tool (a force segment under way: its start)."""
        return self._pieces[i].T_end

    def goal_error(self, i: int, T_meas: np.ndarray) -> float:
        """The tool's distance [m] from command ``i``'s goal position."""
        return float(np.linalg.norm(np.asarray(T_meas)[:3, 3] - self._pieces[i].T_end[:3, 3]))

    def force_piece(self, i: int) -> ForcePiece | None:
        piece = self._pieces[i]
        return piece if isinstance(piece, ForcePiece) else None

    def finish_force(self, i: int, T_end: np.ndarray, s: float) -> None:
        """Force segment ``i`` ended at plan time ``s`` [s] with the tool at ``T_end``: the plan rests
        there (the next command starts from it)."""
        piece = self._pieces[i]
        piece.t_end = s
        piece.T_end[:] = T_end
        if i == len(self._pieces) - 1:
            self.end_time = s
            self.end[:] = T_end

    def cut(self, s: float, here: np.ndarray | None = None) -> None:
        """Drop every command from plan time ``s`` on and rest at the plan's pose there (an abort, once
        the plan clock has brought the set point to rest at ``s``), or at ``here`` (4x4)."""
        if here is None:
            self.sample(s)
            here = self.T.copy()
        self._pieces.clear()
        self._starts.clear()
        self.ids.clear()
        self._append(_Piece(0, s, s, here))

    def sample(self, t: float) -> None:
        if not self._starts or t < self._starts[0]:
            super().sample(t)
            return
        i = bisect.bisect_right(self._starts, t) - 1
        self._pieces[i].eval(t, self.T, self.twist, self.accel, self.jerk)
