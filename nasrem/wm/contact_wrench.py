"""The wrench the tool exerts on what it touches, from the wrist sensor (§3, §4.1.3): what force control reads.

The wrist sensor sits between the flange and the tool; it reads the load the flange side carries: the
force and moment the flange exerts on the tool (Sensory Processing gives it about the sensor origin, in
sensor axes). The tool's own body hangs on it, so at rest in free space it reads the tool's weight held
up. For the tool (mass m, centre of mass c) in quasi-static balance,

    W_flange→tool + W_env→tool + W_gravity = 0,   W_gravity = [m g_t; c × m g_t]  (g_t: gravity in tool axes)

so the wrench the tool exerts on the environment is W_c = -W_env→tool = W_flange→tool + W_gravity. The
tool's inertial load (m a at its centre of mass) is left out: for the shipped half-kilogram tool below
1 m/s² it is under 0.5 N. The steps:

1. sensor frame → the description's tool frame: ``T_tool_sensor`` of the sensor data sheet;
2. → the tool point of C_z (flange · T_ee of C_z, which may differ from the description's tool);
3. + the tool's weight about that point, with gravity rotated into the tool's axes from its measured pose.

:meth:`ContactWrench.compute` gives W_c in the C_z tool point's own axes; :class:`nasrem.wm.kinematics.CzKinematics`
then expresses it in C_z's axes (``wrench_in_cz``).
"""

from __future__ import annotations

import numpy as np

from nasrem.wm.forces import wrench_transform_matrix
from nasrem.wm.representations import invert_transform
from nasrem.wm.robot import Robot


class ContactWrench:
    """The tool's wrench on the environment [N, N m] from the wrist sensor's (module docstring).

    Args:
        robot: the world model (its description gives the sensor's pose, the tool body and gravity).
        T_ee: the C_z tool point in the flange frame (4x4).
    """

    def __init__(self, robot: Robot, T_ee: np.ndarray) -> None:
        desc = robot.description
        self._T_tool_sensor = desc.sensors.wrist.T_tool_sensor if desc is not None else np.eye(4)
        self._T_flange_tool = robot.T_flange_tool
        tool = desc.tool_inertial if desc is not None else None
        self.tool_mass = float(tool.mass) if tool is not None else 0.0
        self._com_tool = np.asarray(tool.com if tool is not None else (0.0, 0.0, 0.0), dtype=float)
        self._g_world = np.asarray(robot.model.gravity.linear, dtype=float).copy()
        self._sensor_to_point = np.eye(6)
        self._com = np.zeros(3)
        self._g = np.zeros(3)
        self._mg = np.zeros(3)
        self.set_tool_point(T_ee)

    def set_tool_point(self, T_ee: np.ndarray) -> None:
        """Select the C_z tool point (flange frame); not in the servo cycle."""
        T_point_tool = invert_transform(T_ee) @ self._T_flange_tool
        T_point_sensor = T_point_tool @ self._T_tool_sensor
        self._sensor_to_point = np.ascontiguousarray(wrench_transform_matrix(T_point_sensor))
        self._com[:] = T_point_tool[:3, :3] @ self._com_tool + T_point_tool[:3, 3]

    def compute(self, wrench_sensor: np.ndarray, R_world_point: np.ndarray, out: np.ndarray) -> np.ndarray:
        """W_c about the C_z tool point in its axes, from SP's wrench (sensor frame) and the point's world
        orientation ``R_world_point`` (3x3). ``out`` (6,) may not alias ``wrench_sensor``."""
        np.matmul(self._sensor_to_point, wrench_sensor, out=out)
        if self.tool_mass > 0.0:
            np.matmul(self._g_world, R_world_point, out=self._g)  # Rᵀ g
            np.multiply(self._g, self.tool_mass, out=self._mg)
            out[:3] += self._mg
            c, f = self._com, self._mg
            out[3] += c[1] * f[2] - c[2] * f[1]
            out[4] += c[2] * f[0] - c[0] * f[2]
            out[5] += c[0] * f[1] - c[1] * f[0]
        return out


__all__ = ["ContactWrench"]
