"""World Modeling's change of SP's joint filter from Task Decomposition's feedback (§2.1).

The note: SP's filtering technique and parameters "would exist as a default setting. A change of
setting would result from feedback from Task Decomposition indicating poor results or a change in time
constraints." The steady-state Kalman filter's process noise (``sp.filter.accel_std_rad_s2``) trades
lag in motion against noise at rest: the configured value keeps the velocity estimate from lagging a
fast plan, and at rest passes the readings' noise on to the velocity estimate, and through the
velocity gain to the torque. With ``sp.retune`` World Modeling watches what TD publishes
(``td.setpoint``: its plan's rate, velocity, acceleration and jerk) and SP's joint speed estimate: once
TD's plan has been still and the arm at rest for ``still_after_s``, it asks SP for the quieter filter
(``still_accel_std_rad_s2``); as soon as TD's plan moves again or a joint moves faster than
``max_rest_speed_rad_s`` (a push, a contact: the quiet filter would lag it), for the configured one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nasrem.config.sections import RetuneConfig

#: A plan term below this is zero (the plans publish exact zeros at rest; this absorbs rounding) [SI].
_PLAN_AT_REST = 1e-9


def plan_still(setpoint: Any) -> bool:
    """TD's ``td.setpoint`` says its plan is at rest: held (plan rate 0), or no velocity, acceleration
    or jerk in joint space [rad/s, rad/s², rad/s³] and in task space [m/s, rad/s, ...]."""
    if float(setpoint["plan_rate"]) == 0.0:
        return True
    return all(
        float(np.max(np.abs(setpoint[name]))) <= _PLAN_AT_REST
        for name in ("qd_d", "qdd_d", "jerk_d", "xd_d", "xdd_d", "xjerk_d")
    )


class FilterRetune:
    """Which filter SP should run, from TD's feedback: ``update`` is called with each coordinator tick's
    ``td.setpoint`` and ``sp.joint_state`` and answers True while the quieter filter is wanted."""

    def __init__(self, cfg: RetuneConfig, rate_hz: float) -> None:
        self.configure(cfg, rate_hz)
        self.still_since: int | None = None

    def configure(self, cfg: RetuneConfig, rate_hz: float) -> None:
        """New ``sp.retune`` parameters (at start, or a run-time ``nasrem set sp.retune.*``)."""
        self.cfg = cfg
        self.still_ticks = round(cfg.still_after_s * rate_hz)

    def update(self, tick: int, setpoint: Any, joint_state: Any) -> bool:
        """True once TD's plan has been still and every joint slower than ``max_rest_speed_rad_s`` since
        at least ``still_after_s`` before servo tick ``tick``."""
        at_rest = plan_still(setpoint) and float(np.max(np.abs(joint_state["qd"]))) < self.cfg.max_rest_speed_rad_s
        if not at_rest:
            self.still_since = None
            return False
        if self.still_since is None:
            self.still_since = tick
        return tick - self.still_since >= self.still_ticks
