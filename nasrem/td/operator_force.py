"""Teleoperation under ``hybrid_force``: the operator's f_0 along the force direction (§2.4.1, §2.4.3).

In teleoperation job assignment replaces the plan's pose with the operator's (z_0, ż_0, z̈_0 in C_o,
which validation makes C_z itself); this machine then decides, cycle by cycle, whether the force
direction n (``td.force.direction``, C_z axes) is position- or force-controlled, from the operator's
press force f_op = n · f_0 (clipped to [0, ``td.force.set_point_n``]: the most an operator may ask for)
and the wrench from the wrist:

- **free** (``ForcePhase.NONE``): every direction follows the operator's pose, along n shifted by the
  clutch offset (below). A touch while free (the force along n above ``contact_n`` on two samples)
  is caught in force control, as a press that is released at once.
- **approach**: the operator asks for a force (f_op ≥ ``contact_n``) and the tool touches nothing: the
  set point along n moves on from where it was at ``approach_speed_m_s`` (a guarded move: the
  operator cannot drive into a surface at speed); no contact within ``approach_max_travel_m`` is
  ``NO_CONTACT``. Asking for no force again goes back to free.
- **press**: n is force-controlled; f_d moves from the force at contact to f_op at most
  ``set_point_n / ramp_s`` newtons per second (a key press or a step of the master is a ramp). The other
  directions follow the operator: sliding while pressing is the operator moving the master.
- **release**: f_op fell below ``contact_n``: f_d ramps down to zero at the same rate (asking again goes
  back to press); then free, with the clutch offset taken so that the tool stays where it is along n
  (the operator has usually pushed the master on past the surface; without the offset the position
  law would drive the tool into it). Later motions of the master move the tool by the same amounts.

Safety as in the autonomous task (:class:`~nasrem.td.force_task.ForceSafety`): a wrench beyond
``limit_n`` or no valid wrench in any phase, contact lost while pressing, each ending force control with
a latched hold (a position hold where the contact was lost).

Forces [N] are the tool's on the environment, positions [m] in C_z.
"""

from __future__ import annotations

import numpy as np

from nasrem.interfaces.vocabulary import ForcePhase, HoldReason
from nasrem.td.force_task import CONTACT_SAMPLES, ForceSafety, ForceTaskParams


class OperatorForce(ForceSafety):
    """The teleoperation phase machine of the module docstring; :meth:`step` once per servo cycle, after
    job assignment wrote the operator's pose into the set point."""

    def __init__(self, params: ForceTaskParams, period_s: float) -> None:
        super().__init__(params, period_s)
        self.offset_n = 0.0  # the clutch offset along n [m]: the tool's position less the operator's
        self._rate = params.set_point_n / params.ramp_s if params.ramp_s > 0 else np.inf  # [N/s]
        self._f = 0.0  # the force set point along n [N]
        self._p_n = 0.0  # the approach's position along n [m]
        self._travel = 0.0
        self._above = 0
        self._contact_p = np.zeros(3)

    @property
    def active(self) -> bool:
        """Touching or about to (a switch of law is refused meanwhile)."""
        return self.phase in (ForcePhase.APPROACH, ForcePhase.PRESS, ForcePhase.RELEASE)

    def _toward(self, target: float) -> None:
        step = self._rate * self.dt
        self._f = min(self._f + step, target) if target > self._f else max(self._f - step, target)

    def step(
        self,
        f_operator: float,
        T_meas: np.ndarray,
        wrench: np.ndarray,
        wrench_valid: bool,
        T_d: np.ndarray,
        xd_d: np.ndarray,
        xdd_d: np.ndarray,
    ) -> HoldReason:
        """One cycle: ``T_d``, ``xd_d``, ``xdd_d`` hold the operator's set point in C_z on entry and the
        executor's on return; ``f_d`` and ``force_controlled`` are set; the safety event if one happened.

        ``f_operator``: the operator's press force along n [N]; ``T_meas``: the tool's pose in C_z;
        ``wrench``: the tool's wrench on the environment in C_z axes, valid if ``wrench_valid``."""
        p = self.p
        self._held_s = 0.0
        if self.phase == ForcePhase.ABORTED:
            return self._latched(T_d, xd_d, xdd_d)
        if self._unsafe(wrench, wrench_valid):
            return self.hold_reason
        n = p.direction
        f_n = float(n @ wrench[:3])
        f_op = min(max(f_operator, 0.0), p.set_point_n)
        asks = f_op >= p.contact_n
        p_meas = T_meas[:3, 3]
        self._above = self._above + 1 if f_n > p.contact_n else 0
        touching = self._above >= CONTACT_SAMPLES
        op_n = float(n @ T_d[:3, 3])  # the operator's position along n
        if self.phase in (ForcePhase.NONE, ForcePhase.APPROACH) and touching:
            self.phase = ForcePhase.PRESS if asks else ForcePhase.RELEASE
            self._f = f_n
            self._low_s = 0.0
            self._contact_p[:] = p_meas
        elif self.phase == ForcePhase.NONE and asks:
            self.phase = ForcePhase.APPROACH
            self._p_n = op_n + self.offset_n
            self._travel = 0.0
        elif self.phase == ForcePhase.APPROACH and not asks:
            self.phase = ForcePhase.NONE
            self.offset_n = self._p_n - op_n  # on from where the approach got to
        elif self.phase == ForcePhase.PRESS and not asks:
            self.phase = ForcePhase.RELEASE
        elif self.phase == ForcePhase.RELEASE and asks:
            self.phase = ForcePhase.PRESS
        self.f_d[:] = 0.0
        self.force_controlled = self.phase in (ForcePhase.PRESS, ForcePhase.RELEASE)
        if self.phase == ForcePhase.NONE:
            self._along_n(T_d, xd_d, xdd_d, op_n + self.offset_n)
        elif self.phase == ForcePhase.APPROACH:
            step = p.approach_speed_m_s * self.dt
            self._p_n += step
            self._travel += step
            self._along_n(T_d, xd_d, xdd_d, self._p_n, p.approach_speed_m_s)
            if self._travel > p.approach_max_travel_m:
                self.abort(HoldReason.NO_CONTACT, T_meas)
        else:  # force-controlled: the set point along n is the tool's own (the law leaves it out)
            self._toward(f_op if self.phase == ForcePhase.PRESS else 0.0)
            self.f_d[:3] = n * self._f
            self._along_n(T_d, xd_d, xdd_d, float(n @ p_meas))
            if self.phase == ForcePhase.PRESS:
                self._contact_lost(f_n, T_meas, self._contact_p)
            elif self._f <= 0.0:  # released: free again, the tool staying where it is along n
                self.phase = ForcePhase.NONE
                self.force_controlled = False
                self.offset_n = float(n @ p_meas) - op_n
                self._above = 0
        return self.hold_reason

    def _along_n(self, T_d: np.ndarray, xd_d: np.ndarray, xdd_d: np.ndarray, p_n: float, v_n: float = 0.0) -> None:
        """Replace the set point's component along n: position ``p_n`` [m], rate ``v_n`` [m/s], no acceleration."""
        n = self.p.direction
        pos = T_d[:3, 3]
        pos += n * (p_n - float(n @ pos))
        xd_d[:3] += n * (v_n - float(n @ xd_d[:3]))
        xdd_d[:3] -= n * float(n @ xdd_d[:3])
