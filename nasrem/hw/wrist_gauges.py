"""The simulated wrist force/torque sensor: strain-gauge readings from the load the tool puts on it.

The plant's own model of the sensor, from its data sheet's geometry (:class:`WristSensorSheet`), not
from the calibration matrix Sensory Processing inverts: the load [f; m] on the sensor is carried by
its spokes, spoke i carrying a force s_i along its gauge's measuring direction n_i at the point r_i,
so that Σ s_i [n_i; r_i × n_i] = [f; m]. With more gauges than the six components the split is
statically indeterminate; spokes of equal stiffness share the load the way that stores the least
elastic energy, Σ s_i² minimal, i.e. s = G⁺ [f; m] with G's columns [n_i; r_i × n_i]. Gauge i then
reads gain_i · s_i + offset_i.

The load comes from MuJoCo's force/torque sensor in the tool frame (about the tool origin); the
sensor frame is the data sheet's ``T_tool_sensor`` in the tool frame, and the wrench is moved there
first: f_s = Rᵀ f_t, m_s = Rᵀ (m_t - p × f_t), with (R, p) the sensor's pose in the tool frame.
"""

from __future__ import annotations

import numpy as np

from nasrem.description.sensors import WristSensorSheet


class WristGauges:
    """Gauge readings [reading units] from the wrench on the tool [N, N m], preallocated.

    Args:
        sheet: the sensor's data sheet.
    """

    def __init__(self, sheet: WristSensorSheet) -> None:
        directions = np.asarray(sheet.directions, dtype=float)
        positions = np.asarray(sheet.positions_m, dtype=float)
        k = directions.shape[0]
        G = np.empty((6, k))
        G[:3] = directions.T
        G[3:] = np.cross(positions, directions).T
        spoke_forces = np.linalg.pinv(G)  # (k, 6): the least-energy split of a load over the spokes
        R = np.asarray(sheet.T_tool_sensor, dtype=float)[:3, :3]
        p = np.asarray(sheet.T_tool_sensor, dtype=float)[:3, 3]
        p_cross = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
        tool_to_sensor = np.zeros((6, 6))
        tool_to_sensor[:3, :3] = R.T
        tool_to_sensor[3:, 3:] = R.T
        tool_to_sensor[3:, :3] = -R.T @ p_cross
        self._readings_per_load = np.ascontiguousarray(
            np.asarray(sheet.gains, dtype=float)[:, None] * spoke_forces @ tool_to_sensor
        )
        self._offsets = np.array(sheet.offsets, dtype=float)
        self.n_gauges = k

    def readings(self, wrench_tool: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Fill ``out`` (k,) with the readings the wrench [f; m] (tool frame, about the tool origin) makes."""
        np.dot(self._readings_per_load, wrench_tool, out=out)
        out += self._offsets
        return out
