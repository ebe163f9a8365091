"""What the WM processes share: the robot model of C_z, reading a record only when it changed."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from nasrem.description.robot_description import RobotDescription, resolve_robot_path
from nasrem.gds.record import ReadMeta, RecordReader
from nasrem.records import CZ_NAMES
from nasrem.wm.kinematics import CoordinateSystem
from nasrem.wm.robot import Robot


class LatestValue:
    """A record reader with its own value buffer and metadata; ``poll()`` is True when it changed."""

    def __init__(self, reader: RecordReader) -> None:
        self.reader = reader
        self.value = reader.new_value()
        self.meta = ReadMeta()
        self._seen = 0

    def poll(self) -> bool:
        """Read when the sequence moved; True when a new consistent value was copied."""
        if self.reader.seq() == self._seen:
            return False
        meta = self.reader.read(self.value, self.meta)
        if meta.seq == 0 or not meta.consistent:
            return False
        self._seen = meta.seq
        return True

    @property
    def published(self) -> bool:
        return self._seen != 0


def cz_from_params(robot: Robot, params: np.ndarray) -> CoordinateSystem:
    """C_z from a ``td.params`` value."""
    return CoordinateSystem(CZ_NAMES[int(params["cz_kind"])], params["T_w"].copy(), params["T_ee"].copy())


def robot_for_cz(cfg: dict[str, Any], cz: CoordinateSystem) -> Robot:
    """The robot model with C_z's T_w as its base and T_ee as its tool (world = the C_z reference)."""
    path = resolve_robot_path(cfg["robot"])
    if path.suffix == ".urdf":
        return Robot.from_urdf(path)
    desc = RobotDescription.load(path)
    return Robot.from_description(dataclasses.replace(desc, T_world_base=cz.T_w, T_flange_tool=cz.T_ee))
