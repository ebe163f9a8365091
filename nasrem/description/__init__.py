"""Robot descriptions: the YAML format, and the MJCF and URDF exported from it."""

from nasrem.description.mjcf import MjcfOptions, to_mjcf
from nasrem.description.robot_description import (
    Link,
    Motor,
    RobotDescription,
    available_robots,
    resolve_robot_path,
)
from nasrem.description.urdf import to_urdf

__all__ = [
    "Link",
    "MjcfOptions",
    "Motor",
    "RobotDescription",
    "available_robots",
    "resolve_robot_path",
    "to_mjcf",
    "to_urdf",
]
