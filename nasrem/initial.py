"""The run's initial joint configuration and C_z, derived once from the configuration.

Every process that needs them (the simulated arm to place the plant, the executor to plan and to hold
its posture) derives them here from the same validated config, so they agree without talking. The
planner of the run's trajectory is :func:`nasrem.td.planner.make_trajectory`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nasrem.config.sections import CoordinatesConfig, Pose, section_of
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics, solve_ik
from nasrem.wm.representations import transform_from_xyz_rpy
from nasrem.wm.robot import Robot


def pose_from_config(pose: Pose | None) -> np.ndarray | None:
    """4x4 from a config pose (None stays None)."""
    if pose is None:
        return None
    return transform_from_xyz_rpy(pose.xyz, pose.rpy)


def coordinate_system(robot: Robot, cz: CoordinatesConfig) -> CoordinateSystem:
    """A coordinate system of the config (``td.C_z``, ``operator.C_o``), with the description's base and
    tool where it gives none."""
    return CoordinateSystem.for_robot(robot, cz.kind, pose_from_config(cz.T_w), pose_from_config(cz.T_ee))


def initial_configuration(cfg: dict[str, Any], robot: Robot | None = None) -> np.ndarray:
    """Initial joint positions: ``plant.initial_q``, else the first joint waypoint; for a Cartesian
    trajectory, the inverse kinematics of the first waypoint seeded with ``plant.initial_q`` (or zeros).
    A configuration the node set resolved (:func:`with_start_configuration`) carries it as ``start_q``."""
    if cfg.get("start_q") is not None:
        return np.array(cfg["start_q"], dtype=float)
    traj = cfg["td"]["trajectory"]
    given = cfg["plant"]["initial_q"]
    if traj["space"] == "joint":
        return np.array(given if given is not None else traj["waypoints"][0], dtype=float)
    robot = robot or Robot.load(cfg["robot"])
    kin = CzKinematics(robot, coordinate_system(robot, section_of(CoordinatesConfig, cfg["td"]["C_z"])))
    seed = np.array(given, dtype=float) if given is not None else np.zeros(robot.dof)
    wp = traj["waypoints"][0]
    return solve_ik(kin, transform_from_xyz_rpy(wp[:3], wp[3:]), seed)


def with_start_configuration(cfg: dict[str, Any]) -> dict[str, Any]:
    """The configuration with its start configuration resolved once, as ``start_q`` [rad | m]: every
    node (the plant too, which has no inverse kinematics of its own) then starts from the same joint
    positions without computing them."""
    if cfg.get("start_q") is not None:
        return cfg
    return {**cfg, "start_q": [float(x) for x in initial_configuration(cfg)]}
