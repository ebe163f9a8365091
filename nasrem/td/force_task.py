"""The force task of ``hybrid_force`` (§2.4.2 planning with force set points, §2.4.3): approach, press,
slide, release, retract, with its safety checks.

After the Cartesian plan's last waypoint (and its dwell) the task runs through its phases
(:class:`nasrem.interfaces.vocabulary.ForcePhase`), each cycle setting the executor's position set point
(T_d, ż_d, z̈_d in C_z), its force set point f_d and whether the force direction n (``td.force.direction``,
C_z axes) is force-controlled:

1. **approach**: position control along n at ``approach_speed_m_s`` (ramped in over 0.1 s) until the
   measured force along n exceeds ``contact_n`` on two samples in a row; no contact within
   ``approach_max_travel_m`` is a safety event (``NO_CONTACT``).
2. **press**: n is force-controlled; f_d ramps (quintic) from the force measured at contact to
   ``set_point_n`` over ``ramp_s``, then holds for ``press_s``. The other directions hold the pose where
   contact began.
3. **slide**: the position set point moves by ``slide_m`` (its part across n) in ``slide_s`` (quintic)
   while pressing.
4. **release**: f_d ramps down to zero over ``release_s``.
5. **retract**: position control again, from the measured pose (no step in the error), by ``retract_m``
   against n in ``retract_s``; then **done**, holding that pose.

Safety (each aborts the task and holds the arm, latched, with its hold reason): the wrench's force
beyond ``limit_n`` in any phase (``FORCE_LIMIT``); in a force-controlled phase, the force along n below
``contact_lost_fraction`` of f_d for ``contact_lost_s``, or the tool ``max_penetration_m`` past the
contact point along n (``CONTACT_LOST``: without it the force law would dive into the missing surface;
the arm then holds the pose where it was lost in position control, as after ``NO_CONTACT``, instead of
the gravity-and-damping hold, which would let it coast on);
from the approach on, no valid wrench (``WRIST_FAULT``); and any other hold (stale inputs, overload) that
lasts longer than ``max_pause_s`` while the task is under way (a shorter one pauses it: the phase's time
stands still while the executor holds, and it goes on after).

All forces are the tool's on the environment [N] (:mod:`nasrem.wm.contact_wrench`), positions [m] in C_z.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from nasrem.config.sections import ForceConfig, TDConfig
from nasrem.interfaces.vocabulary import (
    FORCE_CONTROLLED_PHASES,
    FORCE_SEGMENT_KEYS,
    FORCE_SEGMENT_SIZE,
    POSITION_HOLDS,
    ForcePhase,
    HoldReason,
)
from nasrem.td.planner import rest_to_rest

#: The approach's speed ramps in over this time [s] (a quintic from rest).
APPROACH_RAMP_S = 0.1
#: Samples in a row above the contact threshold that make a contact.
CONTACT_SAMPLES = 2
#: hybrid_force compensates the joints' Coulomb friction at the planned joint rates faded in through
#: zero over this speed [rad/s] (:class:`nasrem.wm.dynamics.FrictionModel`): sliding along the table
#: moves some joints at a few hundredths of a rad/s, and the full PUMA base friction (25 N m) for such a
#: joint pushed the tool sideways by tens of newtons and set it rattling on the surface.
FRICTION_SMOOTHING_RAD_S = 0.05
#: ... and outside force control (the plan, the approach, the retract) over this one: faded over 0.05 rad/s
#: the plan's slow joints kept most of their friction (tool RMS 1.1 mm on puma_cartesian's plan, 0.61 mm
#: on puma_force's first 2 s), unfaded a joint whose planned rate is a tiny ±ε flips the full Coulomb
#: torque each cycle and is kicked (0.009 rad/s on the PUMA's base); over 0.005 rad/s: 0.073 and 0.025 mm.
POSITION_FRICTION_SMOOTHING_RAD_S = 0.005


@dataclass(frozen=True)
class ForceTaskParams:
    """``td.force`` (see the schema for units)."""

    direction: np.ndarray
    set_point_n: float
    approach_speed_m_s: float
    approach_max_travel_m: float
    contact_n: float
    ramp_s: float
    press_s: float
    slide_m: np.ndarray
    slide_s: float
    release_s: float
    retract_m: float
    retract_s: float
    end_dwell_s: float
    limit_n: float
    max_pause_s: float
    contact_lost_fraction: float
    contact_lost_s: float
    max_penetration_m: float

    @classmethod
    def from_config(cls, force: ForceConfig) -> ForceTaskParams:
        """The task of ``td.force``: the direction normalised, the slide across it only."""
        n = np.asarray(force.direction, dtype=float)
        n = n / np.linalg.norm(n)
        slide = np.asarray(force.slide_m, dtype=float)
        skip = ("direction", "slide_m", "after_plan")
        keys = {k: float(v) for k, v in dataclasses.asdict(force).items() if k not in skip}
        return cls(direction=n, slide_m=slide - n * float(n @ slide), **keys)

    @classmethod
    def from_segment(cls, force: ForceConfig, segment: np.ndarray) -> ForceTaskParams:
        """A Level-2 force segment's task: ``td.force`` with the segment's values
        (:func:`pack_segment`, checked by :mod:`nasrem.l2.validation`)."""
        return cls.from_config(dataclasses.replace(force, **unpack_segment(segment)))

    def nominal_length_s(self) -> float:
        """The task's length when contact comes after half the approach's travel [s] (the run's default
        duration adds it to the plan's)."""
        approach = APPROACH_RAMP_S + 0.5 * self.approach_max_travel_m / self.approach_speed_m_s
        return approach + self.ramp_s + self.press_s + self.slide_s + self.release_s + self.retract_s + self.end_dwell_s


def pack_segment(values: dict[str, Any]) -> np.ndarray:
    """The FORCE_SEGMENT_KEYS of ``values`` (a ``td.force`` mapping) in one vector (``l2.command.force``)."""
    out = np.zeros(FORCE_SEGMENT_SIZE)
    i = 0
    for key in FORCE_SEGMENT_KEYS:
        v = np.atleast_1d(np.asarray(values[key], dtype=float))
        out[i : i + v.size] = v
        i += v.size
    return out


def unpack_segment(segment: np.ndarray) -> dict[str, Any]:
    """:func:`pack_segment`'s inverse: the ``td.force`` values (vectors as lists)."""
    out: dict[str, Any] = {}
    i = 0
    for key in FORCE_SEGMENT_KEYS:
        size = 3 if key in ("direction", "slide_m") else 1
        out[key] = [float(x) for x in segment[i : i + size]] if size == 3 else float(segment[i])
        i += size
    return out


def force_task_length_s(td: TDConfig) -> float:
    """The configured force task's nominal length [s]; 0 for a run without one."""
    if td.servo_algorithm != "hybrid_force" or not td.force.after_plan:
        return 0.0
    return ForceTaskParams.from_config(td.force).nominal_length_s()


class ForceSafety:
    """What both force machines share (the autonomous :class:`ForceTask` and the operator's
    :class:`~nasrem.td.operator_force.OperatorForce`): the latched abort with its position hold, the pause
    rule for holds of other causes, and the checks of every cycle (a valid wrench, the force limit)."""

    def __init__(self, params: ForceTaskParams, period_s: float) -> None:
        self.p = params
        self.dt = period_s
        self.phase = ForcePhase.NONE
        self.hold_reason = HoldReason.NONE
        self.force_controlled = False
        self.f_d = np.zeros(6)
        self._hold_T = np.eye(4)
        self._held_s = 0.0  # how long the executor has held for another reason, without a running cycle
        self._low_s = 0.0  # how long the force has been below its share of the set point [s]

    @property
    def active(self) -> bool:
        """Under way: started and not finished or aborted (a switch of law is refused meanwhile)."""
        return self.phase not in (ForcePhase.NONE, ForcePhase.DONE, ForcePhase.ABORTED)

    def held(self, reason: HoldReason) -> None:
        """The executor held this cycle for another reason (stale inputs, overload): the task pauses (its
        phase time stands still) and goes on when the executor runs again, unless the hold lasts longer
        than ``max_pause_s`` while the task is under way: then it ends with that reason (the tool may have
        left the surface, or the surface moved, meanwhile)."""
        self._held_s += self.dt
        if self.active and self._held_s > self.p.max_pause_s:
            self.abort(reason)

    def abort(self, reason: HoldReason, T_meas: np.ndarray | None = None) -> None:
        """End the task on a safety event (latched: the executor holds from now on); for a position hold
        (``POSITION_HOLDS``) at ``T_meas``, the tool's pose when it happened."""
        self.phase = ForcePhase.ABORTED
        self.hold_reason = reason
        self.force_controlled = False
        self.f_d[:] = 0.0
        if T_meas is not None:
            self._hold_T[:] = T_meas

    @property
    def hold_pose(self) -> np.ndarray:
        """Where a position hold (``POSITION_HOLDS``) keeps the tool (4x4 in C_z)."""
        return self._hold_T

    def _latched(self, T_d: np.ndarray, xd_d: np.ndarray, xdd_d: np.ndarray) -> HoldReason:
        """An aborted task's cycle: a position hold rests at the pose where it stopped."""
        if self.hold_reason in POSITION_HOLDS:
            T_d[:] = self._hold_T
            xd_d[:] = 0.0
            xdd_d[:] = 0.0
        return self.hold_reason

    def _unsafe(self, wrench: np.ndarray, wrench_valid: bool) -> bool:
        """No valid wrench, or a force beyond ``limit_n``: the task is aborted (True)."""
        if not wrench_valid:
            self.abort(HoldReason.WRIST_FAULT)
        elif float(np.linalg.norm(wrench[:3])) > self.p.limit_n:
            self.abort(HoldReason.FORCE_LIMIT)
        return self.phase == ForcePhase.ABORTED

    def _contact_lost(self, f_n: float, T_meas: np.ndarray, contact_p: np.ndarray) -> None:
        """While pressing: the force fell away from its set point for ``contact_lost_s``, or the tool went
        ``max_penetration_m`` on past the contact point ``contact_p``: abort with a position hold there."""
        p = self.p
        f_set = float(p.direction @ self.f_d[:3])
        self._low_s = self._low_s + self.dt if f_n < p.contact_lost_fraction * f_set else 0.0
        past = float(p.direction @ (T_meas[:3, 3] - contact_p)) > p.max_penetration_m
        if self._low_s >= p.contact_lost_s or past:
            self.abort(HoldReason.CONTACT_LOST, T_meas)


class ForceTask(ForceSafety):
    """The phase machine of the module docstring, preallocated; :meth:`step` once per servo cycle.

    Outputs after each step: ``phase``, ``force_controlled`` (n is force-controlled this cycle), ``f_d``
    (6,) [N, N m] in C_z axes, and the position set point written into the caller's arrays.

    In shared control the operator's press force (``f_operator`` of :meth:`step`, along n) is blended
    into the task's force set point by ``weight`` while n is force-controlled, as job assignment blends
    the positions: f_d = f_task + w (f_operator - f_task).
    """

    def __init__(self, params: ForceTaskParams, period_s: float) -> None:
        super().__init__(params, period_s)
        self.t_phase = 0.0  # time in the current phase [s] (of running cycles)
        self._p0 = np.zeros(3)  # where the phase's position motion starts [m]
        self._R0 = np.eye(3)
        self._f0 = 0.0  # the force along n where the phase's force ramp starts [N]
        self._f_release = 0.0  # the force along n where the release's ramp starts [N]
        self._contact_p = np.zeros(3)
        self._above = 0
        self._travel = 0.0

    def _enter(self, phase: ForcePhase, p0: np.ndarray) -> None:
        self.phase = phase
        self.t_phase = 0.0
        self._p0[:] = p0

    def step(
        self,
        plan_done: bool,
        T_meas: np.ndarray,
        wrench: np.ndarray,
        wrench_valid: bool,
        T_d: np.ndarray,
        xd_d: np.ndarray,
        xdd_d: np.ndarray,
        f_operator: float | None = None,
        weight: float = 0.0,
    ) -> HoldReason:
        """One cycle: the phase, the set points (into ``T_d``, ``xd_d``, ``xdd_d`` and ``f_d``), and the
        safety event if one happened (else NONE; ``hold_reason`` stays set once the task is aborted).

        ``plan_done``: the position plan has reached its end; ``T_meas``: the tool's pose in C_z;
        ``wrench``: the tool's wrench on the environment in C_z axes, valid if ``wrench_valid``;
        ``f_operator``: shared control's press force along n [N] (None: autonomous), blended by ``weight``."""
        p = self.p
        self._held_s = 0.0
        if self.phase == ForcePhase.ABORTED:
            return self._latched(T_d, xd_d, xdd_d)
        if self.phase == ForcePhase.NONE:
            if not plan_done:
                return HoldReason.NONE
            self._R0[:] = T_d[:3, :3]
            self._enter(ForcePhase.APPROACH, T_d[:3, 3])
            self._travel = 0.0
            self._above = 0
        n = p.direction
        if self.phase != ForcePhase.DONE and self._unsafe(wrench, wrench_valid):
            return self.hold_reason
        f_n = float(n @ wrench[:3])
        target = p.set_point_n if f_operator is None else p.set_point_n + weight * (f_operator - p.set_point_n)
        self.t_phase += self.dt
        t = self.t_phase
        T_d[:3, :3] = self._R0
        xd_d[:] = 0.0
        xdd_d[:] = 0.0
        self.f_d[:] = 0.0
        self.force_controlled = self.phase in FORCE_CONTROLLED_PHASES
        if self.phase == ForcePhase.APPROACH:
            s, sd, sdd, _ = rest_to_rest(t / APPROACH_RAMP_S)
            # the speed ramps in (the quintic's integral of s over the ramp is T/2), then stays
            if t < APPROACH_RAMP_S:
                travel = p.approach_speed_m_s * APPROACH_RAMP_S * _ramp_integral(t / APPROACH_RAMP_S)
                speed, accel = p.approach_speed_m_s * s, p.approach_speed_m_s * sd / APPROACH_RAMP_S
            else:
                travel = p.approach_speed_m_s * (t - 0.5 * APPROACH_RAMP_S)
                speed, accel = p.approach_speed_m_s, 0.0
            self._travel = travel
            T_d[:3, 3] = self._p0 + n * travel
            xd_d[:3] = n * speed
            xdd_d[:3] = n * accel
            self._above = self._above + 1 if f_n > p.contact_n else 0
            if self._above >= CONTACT_SAMPLES:
                self._contact_p[:] = T_meas[:3, 3]
                self._f0 = f_n
                self._low_s = 0.0
                self._enter(ForcePhase.PRESS, T_meas[:3, 3])  # the other directions hold where contact began
                self.force_controlled = True
                T_d[:3, 3] = self._p0
                xd_d[:] = 0.0
                xdd_d[:] = 0.0
                self.f_d[:3] = n * self._f0
            elif travel > p.approach_max_travel_m:
                self.abort(HoldReason.NO_CONTACT, T_meas)
            return self.hold_reason
        if self.phase == ForcePhase.PRESS:
            T_d[:3, 3] = self._p0
            u = t / p.ramp_s if p.ramp_s > 0 else 1.0
            s = rest_to_rest(u)[0]
            self.f_d[:3] = n * (self._f0 + (target - self._f0) * s)
            if t >= p.ramp_s + p.press_s:
                self._f_release = target
                self._enter(ForcePhase.SLIDE if p.slide_m.any() else ForcePhase.RELEASE, self._p0)
        elif self.phase == ForcePhase.SLIDE:
            s, sd, sdd, _ = rest_to_rest(t / p.slide_s)
            T_d[:3, 3] = self._p0 + p.slide_m * s
            xd_d[:3] = p.slide_m * (sd / p.slide_s)
            xdd_d[:3] = p.slide_m * (sdd / p.slide_s**2)
            self.f_d[:3] = n * target
            if t >= p.slide_s:
                self._f_release = target
                self._enter(ForcePhase.RELEASE, T_d[:3, 3].copy())
        elif self.phase == ForcePhase.RELEASE:
            T_d[:3, 3] = self._p0
            u = t / p.release_s if p.release_s > 0 else 1.0
            s = rest_to_rest(u)[0]
            self.f_d[:3] = n * self._f_release * (1.0 - s)
            if u >= 1.0:
                # position control again from where the tool is along n (no step in the position error)
                p_meas = T_meas[:3, 3]
                self._enter(ForcePhase.RETRACT, self._p0 + n * float(n @ (p_meas - self._p0)))
                T_d[:3, 3] = self._p0
                self.force_controlled = False
                return HoldReason.NONE
        elif self.phase == ForcePhase.RETRACT:
            s, sd, sdd, _ = rest_to_rest(t / p.retract_s)
            back = -n * p.retract_m
            T_d[:3, 3] = self._p0 + back * s
            xd_d[:3] = back * (sd / p.retract_s)
            xdd_d[:3] = back * (sdd / p.retract_s**2)
            if t >= p.retract_s:
                self._enter(ForcePhase.DONE, self._p0 + back)
        else:  # DONE
            T_d[:3, 3] = self._p0
            return HoldReason.NONE
        if self.phase in (ForcePhase.PRESS, ForcePhase.SLIDE):
            self._contact_lost(f_n, T_meas, self._contact_p)
        return self.hold_reason


def _ramp_integral(u: float) -> float:
    """∫₀ᵘ s(v) dv of the rest-to-rest quintic s (u in [0, 1]): the distance covered while the speed ramps in."""
    return 2.5 * u**4 - 3.0 * u**5 + u**6
