"""The torque-gain laws' gains (``pd``, ``pd_gravity``, ``feedforward``, resolved rate's inner joint PD),
and the static error of the two that leave model terms to them.

``td.gains.pd_kp`` / ``pd_kv`` not given: diag(A(θ_0)) ω² [N m/rad] and 2 diag(A(θ_0)) ω [N m s/rad] at
ω = ``td.gains.pd_omega``, critically damped per joint at the start configuration θ_0.

``pd`` leaves gravity and friction to its stiffness, ``pd_gravity`` friction: at rest joint i then
settles where its stiffness holds what the law leaves out, e_i = τ_left,i / kp_i, with τ_left the
larger Coulomb torque |c±_i| (plus |g_i(θ)| over the start and the joint waypoints for ``pd``). Viscous
friction and the plan's accelerations only add to it while moving. A run whose
``goals.max_joint_error_rad`` is below that bound cannot meet it, whatever the plan: it is refused
before any process starts (and a run-time switch to such a law), naming the gains and the goal
(measured on puma.yaml, first second: predicted 6.8 mrad for pd_gravity on the base joint, 6.7 mrad
max measured).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nasrem.config.sections import GainsConfig, GoalsConfig, TDConfig
from nasrem.errors import ConfigError
from nasrem.wm.robot import Robot

#: The laws whose static error comes from terms they leave out (gravity and friction, or friction).
LEFT_OUT = {"pd": "gravity and friction", "pd_gravity": "friction"}


def start_inertia(robot: Robot, q0: np.ndarray) -> np.ndarray:
    """diag A(θ_0) [kg m²]; 1 where a kinematics-only description has none (where only pd may run)."""
    inertia = np.diag(robot.inertia(q0)).copy()
    return np.where(inertia > 0.0, inertia, 1.0)


def torque_gains(gains: GainsConfig, inertia_q0: np.ndarray) -> GainsConfig:
    """``td.gains`` with pd_kp and pd_kv made from the start inertia where they are not given."""
    w = gains.pd_omega
    return dataclasses.replace(
        gains,
        pd_kp=gains.pd_kp if gains.pd_kp is not None else tuple((inertia_q0 * w * w).tolist()),
        pd_kv=gains.pd_kv if gains.pd_kv is not None else tuple((2.0 * inertia_q0 * w).tolist()),
    )


def static_error_rad(robot: Robot, td: TDConfig, q0: np.ndarray) -> np.ndarray | None:
    """The per-joint static error bound [rad] of the module docstring for the run's law (None for a law
    that models what it needs)."""
    law = td.servo_algorithm
    if law not in LEFT_OUT:
        return None
    kp = np.broadcast_to(np.asarray(torque_gains(td.gains, start_inertia(robot, q0)).pd_kp, float), (robot.dof,))
    left = np.maximum(np.abs(robot.coulomb_pos), np.abs(robot.coulomb_neg))
    if law == "pd":
        traj = td.trajectory
        poses = [q0] + ([np.asarray(w, float) for w in traj.waypoints] if traj.space == "joint" else [])
        left = left + np.max([np.abs(robot.gravity(q)) for q in poses], axis=0)
    return np.asarray(left / kp)


def check_static_error(robot: Robot, td: TDConfig, goals: GoalsConfig, q0: np.ndarray) -> None:
    """ConfigError when the law's static error bound exceeds ``goals.max_joint_error_rad``."""
    goal = goals.max_joint_error_rad
    err = static_error_rad(robot, td, q0)
    if err is None or goal is None or float(err.max()) <= goal:
        return
    law = td.servo_algorithm
    j = int(np.argmax(err))
    exc = ConfigError(
        "td.servo_algorithm",
        f"{law} leaves {LEFT_OUT[law]} to td.gains.pd_kp: joint {j + 1} settles up to {err[j] * 1e3:.1f} mrad off "
        f"its set point, above goals.max_joint_error_rad {goal * 1e3:g} mrad (static errors per joint "
        f"{', '.join(f'{e * 1e3:.1f}' for e in err)} mrad); raise td.gains.pd_kp, take a law that models them "
        "(computed_torque, feedforward), or raise the goal",
    )
    exc.also_keys = ("td.gains.pd_kp", "goals.max_joint_error_rad")
    raise exc
