"""The run's initial joint configuration and planner, derived once from the configuration.

Every process that needs them (the simulated arm to place the plant, the executor to plan and to hold
its posture) derives them here from the same validated config, so they agree without talking.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nasrem.td.planner import CartesianTrajectory, JointTrajectory
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics, solve_ik
from nasrem.wm.representations import transform_from_xyz_rpy
from nasrem.wm.robot import Robot


def pose_from_config(pose: dict[str, list[float]] | None) -> np.ndarray | None:
    """4x4 from a config pose ``{xyz, rpy}`` (None stays None)."""
    if pose is None:
        return None
    return transform_from_xyz_rpy(pose["xyz"], pose["rpy"])


def coordinate_system(robot: Robot, cfg: dict[str, Any]) -> CoordinateSystem:
    """C_z of the run (``td.C_z``), with the description's base and tool unless given."""
    cz = cfg["td"]["C_z"]
    return CoordinateSystem.for_robot(robot, cz["kind"], pose_from_config(cz["T_w"]), pose_from_config(cz["T_ee"]))


def make_trajectory(cfg: dict[str, Any]) -> JointTrajectory | CartesianTrajectory:
    """The planner of the run's ``td.trajectory``."""
    traj = cfg["td"]["trajectory"]
    cls = JointTrajectory if traj["space"] == "joint" else CartesianTrajectory
    return cls(traj["waypoints"], traj["segment_s"], traj["dwell_s"])


def initial_configuration(cfg: dict[str, Any], robot: Robot | None = None) -> np.ndarray:
    """Initial joint positions: ``plant.initial_q``, else the first joint waypoint; for a Cartesian
    trajectory, the inverse kinematics of the first waypoint seeded with ``plant.initial_q`` (or zeros)."""
    traj = cfg["td"]["trajectory"]
    given = cfg["plant"]["initial_q"]
    if traj["space"] == "joint":
        return np.array(given if given is not None else traj["waypoints"][0], dtype=float)
    robot = robot or Robot.load(cfg["robot"])
    kin = CzKinematics(robot, coordinate_system(robot, cfg))
    seed = np.array(given, dtype=float) if given is not None else np.zeros(robot.dof)
    wp = traj["waypoints"][0]
    return solve_ik(kin, transform_from_xyz_rpy(wp[:3], wp[3:]), seed)
