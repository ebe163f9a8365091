"""The robot's sensor data sheet: the wrist force/torque sensor and the joint encoders (§2.1, table 1; §3).

A real arm ships with data sheets for its sensors, which its vendor and its user share: the plant (the
simulated arm, :mod:`nasrem.hw`) produces readings from them with its own forward models, and Sensory
Processing and World Modeling invert the readings with theirs. Both read the same sheet, and share no
code beyond it, so a sign, frame or transpose error on either side shows in the readings instead of
cancelling.

The sheet is part of the robot description (``sensors:`` in the robot YAML, every key optional)::

    sensors:
      wrist:
        gauges: 8                  # strain gauges on a spoked ("Maltese cross") flexure
        radius_m: 0.05             # spoke radius [m]
        seed: 7                    # the manufactured sensor: the ideal cross perturbed by this seed
        pose: {xyz: [0, 0, 0], rpy: [0, 0, 0]}   # the sensor frame in the tool frame
      encoders:
        counts_per_rev: 65536      # motor-side encoder counts per motor revolution
        coupling: [[1, 0, ...], ...]   # optional: the N x N actuator-to-joint coupling C of fig. 6

The gear ratio G_j from motor to joint is each link's ``motor``; with the coupling the joints follow
the motors as θ = C diag(1/G) θ_m (column j of C: how much each joint turns per turn of motor j's gear
output; none: C = I, independent joints; lower-triangular for a wrist whose motors drive through the
housings of the joints before them). The plant computes the motor angles from the joint angles with
its own inverse of C; SP maps the counts back with the world model's transmission (nasrem.wm.actuators).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: The gauge count of the shipped wrist (the width of the ``hw.sensors`` record's gauge field).
WRIST_GAUGES = 8


@dataclass(frozen=True)
class WristSensorSheet:
    """The wrist sensor as manufactured: where each gauge is, what it measures, its gain and bias.

    Gauge i, at point ``positions_m[i]`` of the sensor frame [m] and measuring along the unit vector
    ``directions[i]``, reads ``gains[i]`` times the force its spoke carries along that direction [N],
    plus ``offsets[i]``. :meth:`calibration_matrix` is the vendor's R_w, with F = R_w (W - offsets) the
    wrench [f; m] about the sensor origin in sensor axes (§3). ``T_tool_sensor`` is the sensor frame's
    pose in the tool frame (the tool is mounted on the sensor's far side).
    """

    positions_m: np.ndarray
    directions: np.ndarray
    gains: np.ndarray
    offsets: np.ndarray
    T_tool_sensor: np.ndarray = field(default_factory=lambda: np.eye(4))

    @property
    def n_gauges(self) -> int:
        """Number of gauges K."""
        return int(self.gains.shape[0])

    @classmethod
    def manufactured(
        cls,
        n_gauges: int = WRIST_GAUGES,
        radius_m: float = 0.05,
        seed: int | None = 7,
        T_tool_sensor: np.ndarray | None = None,
    ) -> WristSensorSheet:
        """The classic spoked wrist of the Scheinman / Lord sensors: ``n_gauges / 2`` spokes at equal
        angles in the sensor's x-y plane, ``radius_m`` from its origin, each with one gauge measuring
        along z (out-of-plane bending) and one tangentially (in-plane bending); the radial direction is
        released by the flexure at the rim. With ``seed`` an int the ideal geometry is perturbed as a
        manufactured sensor is (positions by about 0.5 mm, directions by about 1°, gains by about 2 %),
        deterministically for the seed; ``None`` gives the ideal cross.
        """
        rng = np.random.default_rng(seed) if seed is not None else None
        spokes = n_gauges // 2
        positions = np.empty((n_gauges, 3))
        directions = np.empty((n_gauges, 3))
        gains = np.ones(n_gauges)
        for j in range(spokes):
            a = 2.0 * math.pi * j / spokes
            r = np.array((radius_m * math.cos(a), radius_m * math.sin(a), 0.0))
            tangential = np.array((-math.sin(a), math.cos(a), 0.0))
            axial = np.array((0.0, 0.0, 1.0))
            for col, n in ((2 * j, axial), (2 * j + 1, tangential)):
                r_i = r
                if rng is not None:
                    r_i = r + rng.normal(scale=0.5e-3, size=3)
                    n = n + rng.normal(scale=math.radians(1.0), size=3)
                    n = n / np.linalg.norm(n)
                    gains[col] = 1.0 + rng.normal(scale=0.02)
                positions[col] = r_i
                directions[col] = n
        T = np.eye(4) if T_tool_sensor is None else np.array(T_tool_sensor, dtype=float)
        return cls(positions, directions, gains, np.zeros(n_gauges), T)

    def calibration_matrix(self) -> np.ndarray:
        """(6, K) R_w: column i is [n_i; r_i × n_i] / gain_i (force rows 1, moment rows [m] per reading)."""
        R_w = np.empty((6, self.n_gauges))
        for i in range(self.n_gauges):
            n, r_i, gain = self.directions[i], self.positions_m[i], self.gains[i]
            R_w[:3, i] = n / gain
            R_w[3:, i] = np.cross(r_i, n) / gain
        return R_w


@dataclass(frozen=True)
class EncoderSheet:
    """The joint encoders: motor-side counts per motor revolution (the gear ratio is the link's motor's),
    and the actuator-to-joint coupling C (rows: joints, columns: motors; None: independent joints)."""

    counts_per_rev: int = 65536
    coupling: tuple[tuple[float, ...], ...] | None = None


@dataclass(frozen=True)
class SensorSheet:
    """The robot's sensors: the wrist force/torque sensor and the joint encoders."""

    wrist: WristSensorSheet = field(default_factory=WristSensorSheet.manufactured)
    encoders: EncoderSheet = field(default_factory=EncoderSheet)
