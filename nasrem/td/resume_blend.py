"""The blend from the held arm back onto the paused plan, when the executor resumes after a hold.

While the executor holds (gravity compensation with damping, :mod:`nasrem.td.executor`) the plan
pauses (:mod:`nasrem.td.plan_clock`) but the arm coasts to rest somewhere near the paused set point;
after an executor restart it may be anywhere. Resuming on the paused set point itself would step the
position error, and the control law would drive the arm back at whatever torque that error asks for.
Instead the set point starts at the measured state and an offset from the path fades out:

    z_d(t) = z_plan(s(t)) ⊕ h(t),  h(0) = measured - plan,  ḣ(0) = measured rate - plan rate,
    h(T_b) = ḣ(T_b) = 0,

h a quintic with zero acceleration at both ends (the planner's segment polynomial), so the set point
is continuous in position and velocity at the resume and joins the path smoothly after ``T_b``.

- :class:`JointResumeBlend`: h in joint space [rad or m], added to θ_d and its derivatives.
- :class:`CartesianResumeBlend`: the tool position offset [m] added to p_d, the orientation offset a
  rotation of angle θ(t) about a fixed world axis k applied before R_d (R_d = Rot(k, θ) R_plan), with ω_d,
  ω̇_d and the angular jerk of the product exact.

:func:`blend_ticks` and :func:`ramp_ticks` size the blend and the plan's speed ramp from the plan's own
peak rates (``JointTrajectory.peak_rates``), so the commanded speed stays within the plan's peak speed
(apart from the arm's own velocity at the resume, where the set point starts) and the arm comes back at
the plan's speed, not faster.

Everything is preallocated: :meth:`start` and :meth:`apply` run inside the servo cycle.
"""

from __future__ import annotations

import math

import numpy as np

from nasrem.td.planner import QUINTIC_PEAK_ACCEL, QUINTIC_PEAK_SPEED
from nasrem.wm.representations import so3_exp

#: The shortest blend [s]: a hold of a few cycles still resumes over a tenth of a second.
MIN_BLEND_S = 0.1
#: The longest blend [s]: an offset the speed budget would fade more slowly than this (the arm still
#: moving at nearly the plan's speed, and off the path) fades over this time.
MAX_BLEND_S = 2.0

# Peak of β' for the smoothstep β (the plan's rate ramp): 15/8.
_SMOOTHSTEP_PEAK_SLOPE = 15.0 / 8.0


def blend_ticks(
    offset: np.ndarray, peak_speed: np.ndarray, peak_accel: np.ndarray, rate0: float, period_s: float
) -> int:
    """Ticks for a blend that removes ``offset`` (per component, its absolute value) within the share
    of the plan's ``peak_speed`` that the plan's own speed leaves free, and within half of its
    ``peak_accel`` (same units per component; positive); between :data:`MIN_BLEND_S` and
    :data:`MAX_BLEND_S`.

    While the blend runs the plan's rate is at most (1 + ``rate0``)/2 (:func:`ramp_ticks` makes the
    ramp at least twice as long), so the plan moves the set point at most (1 + rate0)/2 of its peak
    speed and the blend gets the other (1 - rate0)/2: together within the plan's peak speed.
    """
    share = 0.5 * (1.0 - min(max(rate0, 0.0), 1.0))
    t = MIN_BLEND_S
    for d, v, a in zip(offset, peak_speed, peak_accel, strict=True):
        d = abs(float(d))
        if d == 0.0:
            continue
        t = max(t, math.sqrt(2.0 * QUINTIC_PEAK_ACCEL * d / a))
        t = max(t, QUINTIC_PEAK_SPEED * d / (share * v) if share > 0.0 else math.inf)
    return max(1, math.ceil(min(t, MAX_BLEND_S) / period_s - 1e-9))


def ramp_ticks(plan_speed: np.ndarray, peak_accel: np.ndarray, rate0: float, blend: int, period_s: float) -> int:
    """Ticks of the plan's rate ramp from ``rate0`` to 1: at least twice the blend (so ṡ <= (1 + rate0)/2
    while the blend still moves the set point), and long enough that the ramp's s̈ z'(s) stays within
    ``peak_accel`` at the paused point's plan speed ``plan_speed`` (per component, |z'(s)|): the arm
    regains the plan's speed at the plan's own peak acceleration."""
    t = 2 * blend * period_s
    for v, a in zip(plan_speed, peak_accel, strict=True):
        t = max(t, _SMOOTHSTEP_PEAK_SLOPE * (1.0 - rate0) * abs(float(v)) / a)
    return max(2 * blend, math.ceil(t / period_s - 1e-9), 1)


class _FadingQuintic:
    """h(t) on [0, T] from (h0, ḣ0) to (0, 0) with zero acceleration at both ends, per component."""

    def __init__(self, dim: int) -> None:
        self.c = np.zeros((6, dim))
        self._basis = np.zeros((4, 6))
        self._basis[0, 0], self._basis[1, 1], self._basis[2, 2], self._basis[3, 3] = 1.0, 1.0, 2.0, 6.0
        #: rows: h, ḣ, ḧ, h⃛ at the last :meth:`eval`
        self.out = np.zeros((4, dim))
        self._tmp = np.zeros(dim)

    def set(self, h0: np.ndarray, hd0: np.ndarray, T: float) -> None:
        # The planner's segment coefficients with p1 = v1 = 0 (d = -h0), written in place.
        c, tmp = self.c, self._tmp
        c[0] = h0
        c[1] = hd0
        c[2] = 0.0
        np.multiply(h0, -10.0 / T**3, out=c[3])
        np.multiply(hd0, -6.0 / T**2, out=tmp)
        c[3] += tmp
        np.multiply(h0, 15.0 / T**4, out=c[4])
        np.multiply(hd0, 8.0 / T**3, out=tmp)
        c[4] += tmp
        np.multiply(h0, -6.0 / T**5, out=c[5])
        np.multiply(hd0, -3.0 / T**4, out=tmp)
        c[5] += tmp

    def eval(self, t: float) -> np.ndarray:
        t2 = t * t
        t3 = t2 * t
        t4 = t3 * t
        B = self._basis
        B[0, 1], B[0, 2], B[0, 3], B[0, 4], B[0, 5] = t, t2, t3, t4, t4 * t
        B[1, 2], B[1, 3], B[1, 4], B[1, 5] = 2 * t, 3 * t2, 4 * t3, 5 * t4
        B[2, 3], B[2, 4], B[2, 5] = 6 * t, 12 * t2, 20 * t3
        B[3, 4], B[3, 5] = 24 * t, 60 * t2
        np.matmul(B, self.c, out=self.out)
        return self.out


class JointResumeBlend:
    """The joint-space offset h(t) [rad or m] of the set point from the plan after a resume."""

    def __init__(self, dof: int) -> None:
        self._h = _FadingQuintic(dof)
        self.active = False
        self._tick0 = 0
        self._ticks = 0
        self._dt = 0.0

    def start(self, tick: int, offset: np.ndarray, offset_rate: np.ndarray, ticks: int, period_s: float) -> None:
        """Fade ``offset`` = measured θ - plan θ_d and ``offset_rate`` = θ̇ - plan θ̇_d [/s] to 0 over
        ``ticks`` sample ticks from sample ``tick``."""
        self._dt = period_s
        self._tick0, self._ticks = tick, ticks
        self._h.set(offset, offset_rate, ticks * period_s)
        self.active = True

    def apply(self, tick: int, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray) -> None:
        """Add h and its derivatives at sample ``tick`` to the plan's set point (in place); ends the
        blend once ``tick`` is past it."""
        k = tick - self._tick0
        if not self.active or k >= self._ticks:
            self.active = False
            return
        h = self._h.eval(k * self._dt)
        pos += h[0]
        vel += h[1]
        acc += h[2]
        jerk += h[3]


def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> np.ndarray:
    """a x b into ``out`` (3-vectors; no temporaries; ``out`` must not be ``a`` or ``b``)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


class CartesianResumeBlend:
    """The tool-pose offset of the set point from a Cartesian plan after a resume (C_z = world).

    Position: p_d = p_plan + h_p(t) [m]. Orientation: R_d = Rot(k, θ(t)) R_plan, a rotation about the
    fixed world axis k by θ(t) [rad] fading to 0, so ω_d = k θ̇ + Rot ω_plan and its derivatives follow
    exactly from the product.
    """

    def __init__(self) -> None:
        self._hp = _FadingQuintic(3)
        self._theta = _FadingQuintic(1)
        self.axis = np.array([0.0, 0.0, 1.0])
        self.active = False
        self._tick0 = 0
        self._ticks = 0
        self._dt = 0.0
        self._rot = np.eye(3)
        self._R = np.eye(3)
        self._w = np.zeros(3)  # Rot ω_plan
        self._a = np.zeros(3)  # Rot ω̇_plan
        self._j = np.zeros(3)  # Rot (angular jerk of the plan)
        self._kw = np.zeros(3)  # k θ̇
        self._c1 = np.zeros(3)
        self._c2 = np.zeros(3)
        self._th0 = np.zeros(1)
        self._thd0 = np.zeros(1)
        self._rv = np.zeros(3)

    def start(
        self,
        tick: int,
        offset_m: np.ndarray,
        offset_rate_m_s: np.ndarray,
        axis: np.ndarray,
        angle_rad: float,
        angle_rate_rad_s: float,
        ticks: int,
        period_s: float,
    ) -> None:
        """Fade the position offset (measured - plan, [m], [m/s]) and the rotation ``angle_rad`` about
        the world ``axis`` (unit; R_measured = Rot(axis, angle) R_plan) with its rate to 0 over ``ticks``
        sample ticks from sample ``tick``."""
        self._dt = period_s
        self._tick0, self._ticks = tick, ticks
        T = ticks * period_s
        self._hp.set(offset_m, offset_rate_m_s, T)
        self.axis[:] = axis
        self._th0[0] = angle_rad
        self._thd0[0] = angle_rate_rad_s
        self._theta.set(self._th0, self._thd0, T)
        self.active = True

    def apply(self, tick: int, T_d: np.ndarray, twist: np.ndarray, accel: np.ndarray, jerk: np.ndarray) -> None:
        """Apply the offset at sample ``tick`` to the plan's pose ``T_d`` (4x4) and its twist [v; ω],
        acceleration and jerk (6,) (in place); ends the blend once ``tick`` is past it."""
        k = tick - self._tick0
        if not self.active or k >= self._ticks:
            self.active = False
            return
        t = k * self._dt
        hp = self._hp.eval(t)
        T_d[:3, 3] += hp[0]
        twist[:3] += hp[1]
        accel[:3] += hp[2]
        jerk[:3] += hp[3]
        th = self._theta.eval(t)
        theta, thd, thdd, thddd = float(th[0, 0]), float(th[1, 0]), float(th[2, 0]), float(th[3, 0])
        kax = self.axis
        np.multiply(kax, theta, out=self._rv)
        rot = so3_exp(self._rv, out=self._rot)
        np.matmul(rot, T_d[:3, :3], out=self._R)
        T_d[:3, :3] = self._R
        w, a, j, kw, c1, c2 = self._w, self._a, self._j, self._kw, self._c1, self._c2
        np.matmul(rot, twist[3:], out=w)
        np.matmul(rot, accel[3:], out=a)
        np.matmul(rot, jerk[3:], out=j)
        np.multiply(kax, thd, out=kw)
        # ω = k θ̇ + Rot ω_p
        np.add(kw, w, out=twist[3:])
        # ω̇ = k θ̈ + Rot ω̇_p + (k θ̇) x (Rot ω_p)
        _cross(kw, w, c1)
        np.add(a, c1, out=accel[3:])
        np.multiply(kax, thdd, out=c2)
        accel[3:] += c2
        # ω⃛ = k θ⃛ + Rot j_p + 2 (k θ̇) x (Rot ω̇_p) + (k θ̈) x (Rot ω_p) + (k θ̇) x ((k θ̇) x (Rot ω_p))
        jj = jerk[3:]
        np.multiply(kax, thddd, out=jj)
        jj += j
        _cross(kw, a, c2)
        c2 *= 2.0
        jj += c2
        _cross(kax, w, c2)
        c2 *= thdd
        jj += c2
        _cross(kw, c1, c2)
        jj += c2
