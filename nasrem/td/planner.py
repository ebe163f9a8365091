"""Servo Task Decomposition planning (§2.4.2): smooth trajectories through configured waypoints.

Each segment between two waypoints is a quintic polynomial in time, so position, velocity and
acceleration are continuous and jerk is bounded. Interior waypoints are passed with a velocity from
the neighbouring segments' mean slopes (zero where the path turns back, so no overshoot), zero
acceleration; the path starts and ends at rest. After the last segment the planner holds the final
waypoint.

- :class:`JointTrajectory`: z_d = θ_d in joint space, with θ̇_d, θ̈_d and jerk.
- :class:`CartesianTrajectory`: poses in C_z = world (xyz [m] + rpy [rad] waypoints): the position
  follows the same quintic scheme; the orientation turns about the fixed axis between consecutive
  waypoint orientations with a rest-to-rest quintic angle, so ω_d, ω̇_d are along that axis.

Both evaluate into preallocated arrays (``sample(t)``) for use in the servo cycle. ``t`` is the plan's
own time, which the executor stops while it holds (:mod:`nasrem.td.plan_clock`). ``peak_rates()`` gives
the plan's peak speeds and accelerations, which bound how fast a resume brings the arm back to the path
(:mod:`nasrem.td.resume_blend`).
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence

import numpy as np

from nasrem.config.sections import TrajectoryConfig
from nasrem.errors import ConfigError
from nasrem.td.kernels import quintic_segment
from nasrem.wm.representations import matrix_to_angle_axis, rpy_to_matrix

#: Peak speed and acceleration of a quintic rest-to-rest move of length d over T: 15/8 d/T and
#: 10/√3 d/T² (the peaks of σ' and σ'' of :func:`rest_to_rest`).
QUINTIC_PEAK_SPEED = 15.0 / 8.0
QUINTIC_PEAK_ACCEL = 10.0 / math.sqrt(3.0)


def rest_to_rest(u: float) -> tuple[float, float, float, float]:
    """σ(u) = 10u³ - 15u⁴ + 6u⁵, the rest-to-rest quintic on u in [0, 1] (clamped), and its first three
    derivatives in u."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0, 0.0
    u2, u3 = u * u, u * u * u
    return (
        10 * u3 - 15 * u3 * u + 6 * u3 * u2,
        30 * u2 - 60 * u3 + 30 * u2 * u2,
        60 * u - 180 * u2 + 120 * u3,
        60 - 360 * u + 360 * u2,
    )


def _knot_velocities(points: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Velocities at the waypoints: 0 at the ends; at interior points the mean of the adjacent slopes,
    or 0 where the slopes change sign (a turning point)."""
    n = len(points)
    v = np.zeros_like(points)
    for i in range(1, n - 1):
        s0 = (points[i] - points[i - 1]) / durations[i - 1]
        s1 = (points[i + 1] - points[i]) / durations[i]
        v[i] = np.where(s0 * s1 > 0, 0.5 * (s0 + s1), 0.0)
    return v


def _quintic_coefficients(p0: np.ndarray, p1: np.ndarray, v0: np.ndarray, v1: np.ndarray, T: float) -> np.ndarray:
    """(6, dim) coefficients of p(τ) = Σ c_k τ^k on [0, T] with zero acceleration at both ends."""
    d = p1 - p0
    c = np.zeros((6, len(p0)))
    c[0], c[1] = p0, v0
    c[3] = (10 * d - (6 * v0 + 4 * v1) * T) / T**3
    c[4] = (-15 * d + (8 * v0 + 7 * v1) * T) / T**4
    c[5] = (6 * d - (3 * v0 + 3 * v1) * T) / T**5
    return c


class _PiecewiseQuintic:
    """Quintic segments through ``points`` with ``durations`` [s] from plan time ``t0``, at rest at both
    ends with the velocities of :func:`_knot_velocities` at the inner points."""

    def __init__(self, points: np.ndarray, durations: np.ndarray, t0: float) -> None:
        self.points = points
        self.durations = np.asarray(durations, dtype=float)
        self.t_knots = t0 + np.concatenate([[0.0], np.cumsum(durations)])
        v = _knot_velocities(points, durations)
        self.coeffs = [
            _quintic_coefficients(points[i], points[i + 1], v[i], v[i + 1], float(durations[i]))
            for i in range(len(durations))
        ]
        self._knots = [float(x) for x in self.t_knots]
        self._coeff_stack = np.stack(self.coeffs)  # (segments, 6, dof), for positions()

    def eval(self, t: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray) -> None:
        knots = self._knots  # (Python floats: a comparison with a numpy scalar costs µs)
        if t <= knots[0]:
            pos[:] = self.points[0]
            vel[:] = acc[:] = jerk[:] = 0.0
            return
        if t >= knots[-1]:
            pos[:] = self.points[-1]
            vel[:] = acc[:] = jerk[:] = 0.0
            return
        i = bisect.bisect_right(knots, t) - 1
        # [p; v; a; j] at τ in one compiled call (nasrem.td.kernels): as numpy calls it was five.
        quintic_segment(self.coeffs[i], t - knots[i], pos, vel, acc, jerk)

    def positions(self, t: np.ndarray) -> np.ndarray:
        """Positions at many times at once, (n, dof) for t of shape (n,) [s]: what :meth:`eval` gives
        one by one (the monitor's tracking reference; not for the cycle: it allocates)."""
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.t_knots, t, side="right") - 1, 0, len(self.coeffs) - 1)
        tau = t - self.t_knots[i]
        powers = tau[:, None] ** np.arange(6)
        out = np.einsum("nk,nkd->nd", powers, self._coeff_stack[i])
        out[t <= self.t_knots[0]] = self.points[0]  # as eval(): at rest outside the plan
        out[t >= self.t_knots[-1]] = self.points[-1]
        return out


#: Two blended motions overlap by this share of the shorter of the first's last segment and the
#: second's first.
BLEND_SHARE = 0.5


def blend_overlap_s(before: _PiecewiseQuintic, after_durations: np.ndarray) -> float:
    """How long [s] motion ``before`` and the one blended after it (segment durations
    ``after_durations``) overlap."""
    return BLEND_SHARE * min(float(before.durations[-1]), float(after_durations[0]))


class Overlap:
    """Two motions blended without a stop between them, by superposition: the second starts
    :func:`blend_overlap_s` before the first ends, and while both run the set point is the first's plus
    the second's displacement from its start, θ(t) = θ₁(t) + θ₂(t) - θ₂(t₂), and the same for each
    derivative. Both rest-to-rest motions are C² at their ends, so the sum joins each of them without a
    step in position, velocity or acceleration; it passes near, not through, the goal between them.
    ``t_knots``: the overlap's start and end (plan time [s])."""

    def __init__(self, first: _PiecewiseQuintic, second: _PiecewiseQuintic) -> None:
        self.first, self.second = first, second
        self.t_knots = np.array([second.t_knots[0], first.t_knots[-1]])
        self.points = np.vstack([first.points[-1], first.points[-1]])  # (its shape: the dof)
        self._b = np.zeros((4, first.points.shape[1]))

    def eval(self, t: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray) -> None:
        self.first.eval(t, pos, vel, acc, jerk)
        b = self._b
        self.second.eval(t, b[0], b[1], b[2], b[3])
        pos += b[0] - self.second.points[0]
        vel += b[1]
        acc += b[2]
        jerk += b[3]

    def positions(self, t: np.ndarray) -> np.ndarray:
        """Positions at many times at once (allocates: for monitors)."""
        return self.first.positions(t) + self.second.positions(t) - self.second.points[0]


def _sample_times(t_knots: np.ndarray, per_segment: int) -> np.ndarray:
    """Times [s] ``per_segment`` per segment over the moving part of a plan (for its peak rates)."""
    return np.concatenate([np.linspace(a, b, per_segment, endpoint=False) for a, b in itertools.pairwise(t_knots)])


def _durations(segment_s: Sequence[float], n_points: int) -> np.ndarray:
    d = np.asarray(segment_s, dtype=float)
    if len(d) == 1 and n_points > 2:
        d = np.full(n_points - 1, d[0])
    if len(d) != max(n_points - 1, 1):
        raise ConfigError("td.trajectory.segment_s", f"expected 1 or {n_points - 1} durations, got {len(d)}")
    return d


class JointTrajectory:
    """θ_d(t) through joint-space waypoints (N values each, [rad or m]); starts after ``dwell_s``."""

    def __init__(self, waypoints: Sequence[Sequence[float]], segment_s: Sequence[float], dwell_s: float = 0.0) -> None:
        pts = np.asarray(waypoints, dtype=float)
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        self.dof = pts.shape[1]
        self._pq = _PiecewiseQuintic(pts, _durations(segment_s, len(pts)), dwell_s)
        self.duration_s = float(self._pq.t_knots[-1] + dwell_s)
        self.pos = np.zeros(self.dof)
        self.vel = np.zeros(self.dof)
        self.acc = np.zeros(self.dof)
        self.jerk = np.zeros(self.dof)

    @property
    def start(self) -> np.ndarray:
        return self._pq.points[0]

    def sample(self, t: float) -> None:
        """Fill ``pos``, ``vel`` [/s], ``acc`` [/s²], ``jerk`` [/s³] at time t [s]."""
        self._pq.eval(t, self.pos, self.vel, self.acc, self.jerk)

    def positions(self, t: np.ndarray) -> np.ndarray:
        """θ_d at many times t [s] at once, (n, dof) [rad] (allocates: for monitors, not the cycle)."""
        return self._pq.positions(t)

    def peak_rates(self, per_segment: int = 500) -> tuple[np.ndarray, np.ndarray]:
        """Per joint the plan's peak |θ̇_d| [rad/s or m/s] and |θ̈_d| [/s²], sampled ``per_segment``
        times per segment (not for the cycle: it allocates)."""
        return piece_peak_rates(self._pq, per_segment)


def piece_peak_rates(piece: _PiecewiseQuintic | Overlap, per_segment: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """Per joint the peak |velocity| and |acceleration| of quintic segments, sampled ``per_segment``
    times per segment."""
    dof = piece.points.shape[1]
    v, a = np.zeros(dof), np.zeros(dof)
    out = np.zeros((4, dof))
    for t in _sample_times(piece.t_knots, per_segment):
        piece.eval(float(t), *out)
        np.maximum(v, np.abs(out[1]), out=v)
        np.maximum(a, np.abs(out[2]), out=a)
    return v, a


class CartesianTrajectory:
    """A tool-pose path in C_z = world through xyz [m] + rpy [rad] waypoints; starts after ``dwell_s``.

    After ``sample(t)``: ``T`` (4x4 desired pose), ``twist`` [v; ω], ``accel`` [v̇; ω̇], ``jerk`` (6,).
    """

    def __init__(self, waypoints: Sequence[Sequence[float]], segment_s: Sequence[float], dwell_s: float = 0.0) -> None:
        pts = np.asarray(waypoints, dtype=float)
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        durations = _durations(segment_s, len(pts))
        self._pos = _PiecewiseQuintic(pts[:, :3], durations, dwell_s)
        self._R = [rpy_to_matrix(*p[3:]) for p in pts]
        self._axes, self._angles = [], []
        for i in range(len(pts) - 1):
            axis, angle = matrix_to_angle_axis(self._R[i].T @ self._R[i + 1])
            self._axes.append(self._R[i] @ axis)  # world axes
            self._angles.append(angle)
        self._ang = [
            _quintic_coefficients(np.zeros(1), np.array([a]), np.zeros(1), np.zeros(1), float(T))
            for a, T in zip(self._angles, durations, strict=True)
        ]
        self.t_knots = self._pos.t_knots
        self.duration_s = float(self.t_knots[-1] + dwell_s)
        self.T = np.eye(4)
        self.twist = np.zeros(6)
        self.accel = np.zeros(6)
        self.jerk = np.zeros(6)
        self._p, self._v, self._a, self._j = (np.zeros(3) for _ in range(4))

    @property
    def start(self) -> np.ndarray:
        """The first waypoint's pose, 4x4."""
        T = np.eye(4)
        T[:3, :3] = self._R[0]
        T[:3, 3] = self._pos.points[0]
        return T

    def peak_rates(self, per_segment: int = 200) -> tuple[np.ndarray, np.ndarray]:
        """The plan's peak speeds [|v| m/s, |ω| rad/s] and accelerations [|v̇| m/s², |ω̇| rad/s²] (norms),
        sampled ``per_segment`` times per segment (not for the cycle: it overwrites the sample arrays)."""
        v, a = np.zeros(2), np.zeros(2)
        for t in _sample_times(self.t_knots, per_segment):
            self.sample(float(t))
            v[0] = max(v[0], float(np.linalg.norm(self.twist[:3])))
            v[1] = max(v[1], float(np.linalg.norm(self.twist[3:])))
            a[0] = max(a[0], float(np.linalg.norm(self.accel[:3])))
            a[1] = max(a[1], float(np.linalg.norm(self.accel[3:])))
        return v, a

    def sample(self, t: float) -> None:
        """Fill ``T``, ``twist`` [v m/s; ω rad/s], ``accel`` [/s²] and ``jerk`` [/s³] at time t [s]."""
        self._pos.eval(t, self._p, self._v, self._a, self._j)
        self.T[:3, 3] = self._p
        self.twist[:3], self.accel[:3], self.jerk[:3] = self._v, self._a, self._j
        if t <= self.t_knots[0] or t >= self.t_knots[-1]:
            self.T[:3, :3] = self._R[0] if t <= self.t_knots[0] else self._R[-1]
            self.twist[3:] = self.accel[3:] = self.jerk[3:] = 0.0
            return
        i = int(np.searchsorted(self.t_knots, t, side="right")) - 1
        tau = t - self.t_knots[i]
        c = self._ang[i][:, 0]
        th = c[3] * tau**3 + c[4] * tau**4 + c[5] * tau**5
        thd = 3 * c[3] * tau**2 + 4 * c[4] * tau**3 + 5 * c[5] * tau**4
        thdd = 6 * c[3] * tau + 12 * c[4] * tau**2 + 20 * c[5] * tau**3
        thddd = 6 * c[3] + 24 * c[4] * tau + 60 * c[5] * tau**2
        k = self._axes[i]
        # Rotation about the world-fixed axis k: R(t) = Rot(k, θ) R_i.
        kx, ky, kz = k
        s, co = np.sin(th), np.cos(th)
        v = 1 - co
        Rk = np.array(
            [
                [kx * kx * v + co, kx * ky * v - kz * s, kx * kz * v + ky * s],
                [kx * ky * v + kz * s, ky * ky * v + co, ky * kz * v - kx * s],
                [kx * kz * v - ky * s, ky * kz * v + kx * s, kz * kz * v + co],
            ]
        )
        self.T[:3, :3] = Rk @ self._R[i]
        self.twist[3:] = k * thd
        self.accel[3:] = k * thdd
        self.jerk[3:] = k * thddd


def make_trajectory(traj: TrajectoryConfig) -> JointTrajectory | CartesianTrajectory:
    """The planner of the run's ``td.trajectory``."""
    cls = JointTrajectory if traj.space == "joint" else CartesianTrajectory
    return cls(traj.waypoints, traj.segment_s, traj.dwell_s)
