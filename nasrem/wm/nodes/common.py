"""What the WM processes share: the robot model of C_z."""

from __future__ import annotations

import dataclasses

import numpy as np

from nasrem.config.sections import RobotSource
from nasrem.description.robot_description import RobotDescription
from nasrem.interfaces.vocabulary import CZ_NAMES
from nasrem.wm.kinematics import CoordinateSystem
from nasrem.wm.robot import Robot


def cz_from_params(robot: Robot, params: np.ndarray) -> CoordinateSystem:
    """C_z from a ``td.params`` value."""
    return CoordinateSystem(CZ_NAMES[int(params["cz_kind"])], params["T_w"].copy(), params["T_ee"].copy())


def robot_for_cz(robot: RobotSource, cz: CoordinateSystem) -> Robot:
    """The robot model with C_z's T_w as its base and T_ee as its tool (world = the C_z reference)."""
    desc = RobotDescription.load(robot)
    # The new world is the C_z reference frame: gravity, given in the description's world, turns with it
    # (R_ref_world = R_w · R_world_base⁻¹).
    R_ref_world = cz.T_w[:3, :3] @ desc.T_world_base[:3, :3].T
    g = R_ref_world @ np.asarray(desc.gravity)
    return Robot.from_description(
        dataclasses.replace(
            desc, T_world_base=cz.T_w, T_flange_tool=cz.T_ee, gravity=(float(g[0]), float(g[1]), float(g[2]))
        )
    )
