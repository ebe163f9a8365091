"""The checks of a robot description's keys as it is read: each value typed and ranged, naming its key
(no third-party schema library needed). :meth:`RobotDescription.from_dict` and the URDF/MJCF overlays
(:mod:`nasrem.description.robot_file`) read through it; what it builds is
:mod:`nasrem.description.robot_description`'s."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nasrem.description.robot_description import (
    JOINT_TYPES,
    LINK_PARAMETERS,
    MAX_COUPLING_CONDITION,
    Link,
    Motor,
    ToolInertial,
    _inertia_matrix,
    pose_from_xyz_rpy,
)
from nasrem.description.sensors import WRIST_GAUGES, EncoderSheet, SensorSheet, WristSensorSheet
from nasrem.errors import ConfigError, raise_all


class DescriptionReader:
    """Small typed checks that name the key at fault (no third-party schema library needed)."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, message: str) -> ConfigError:
        return ConfigError(key, message, self.source)

    def allowed_keys(self, key: str, data: dict[str, Any], allowed: set[str]) -> None:
        for k in data:
            if k not in allowed:
                raise self.fail(f"{key}.{k}" if key else str(k), f"unknown key; allowed: {', '.join(sorted(allowed))}")

    def number(self, key: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(key, f"expected a finite number, got {value!r}")
        return float(value)

    def string(self, key: str, value: Any) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"expected a non-empty string, got {value!r}")
        return value

    def choice(self, key: str, value: Any, allowed: tuple[str, ...]) -> str:
        if value not in allowed:
            raise self.fail(key, f"{value!r} is not one of {', '.join(allowed)}")
        return str(value)

    def vector(self, key: str, value: Any, n: int) -> list[float]:
        if not isinstance(value, list | tuple) or len(value) != n:
            raise self.fail(key, f"expected a list of {n} numbers, got {value!r}")
        return [self.number(f"{key}[{i}]", x) for i, x in enumerate(value)]

    def pose(self, key: str, value: Any) -> np.ndarray:
        if value is None:
            return np.eye(4)
        if not isinstance(value, dict):
            raise self.fail(key, "expected a mapping with xyz and rpy")
        self.allowed_keys(key, value, {"xyz", "rpy"})
        xyz = self.vector(f"{key}.xyz", value.get("xyz", [0, 0, 0]), 3)
        rpy = self.vector(f"{key}.rpy", value.get("rpy", [0, 0, 0]), 3)
        return pose_from_xyz_rpy(np.array(xyz), np.array(rpy))

    def tool(self, key: str, value: Any) -> tuple[np.ndarray, ToolInertial]:
        """``tool: {xyz, rpy, mass, com, inertia}``: its frame in the flange's and its own body."""
        if value is None:
            return np.eye(4), ToolInertial()
        if not isinstance(value, dict):
            raise self.fail(key, "expected a mapping with xyz and rpy (and mass, com, inertia)")
        self.allowed_keys(key, value, {"xyz", "rpy", "mass", "com", "inertia"})
        T = self.pose(key, {k: value[k] for k in ("xyz", "rpy") if k in value})
        mass = self.number(f"{key}.mass", value.get("mass", 0.0))
        if mass < 0:
            raise self.fail(f"{key}.mass", f"must be >= 0 [kg], got {mass:g}")
        com = self.vector(f"{key}.com", value.get("com", [0, 0, 0]), 3)
        inertia = self.vector(f"{key}.inertia", value.get("inertia", [0, 0, 0, 0, 0, 0]), 6)
        w = np.linalg.eigvalsh(_inertia_matrix(tuple(inertia)))
        if w.min() < -1e-12:
            raise self.fail(f"{key}.inertia", f"inertia tensor {inertia} is not positive semi-definite")
        if w[0] + w[1] < w[2] * (1 - 1e-9):
            raise self.fail(
                f"{key}.inertia",
                f"inertia tensor {inertia} is not a body's: its principal moments {w.round(6).tolist()} break "
                "A + B >= C",
            )
        return T, ToolInertial(mass, (com[0], com[1], com[2]), tuple(inertia))  # type: ignore[arg-type]

    def sensors(self, key: str, value: Any, dof: int) -> SensorSheet:
        if value is None:
            return SensorSheet()
        if not isinstance(value, dict):
            raise self.fail(key, "expected a mapping with wrist and encoders")
        self.allowed_keys(key, value, {"wrist", "encoders"})
        wrist = value.get("wrist") or {}
        if not isinstance(wrist, dict):
            raise self.fail(f"{key}.wrist", "expected a mapping")
        self.allowed_keys(f"{key}.wrist", wrist, {"gauges", "radius_m", "seed", "pose"})
        gauges = self.number(f"{key}.wrist.gauges", wrist.get("gauges", WRIST_GAUGES))
        if gauges != WRIST_GAUGES:
            raise self.fail(
                f"{key}.wrist.gauges", f"the hw.sensors record carries {WRIST_GAUGES} gauges, got {gauges:g}"
            )
        radius = self.number(f"{key}.wrist.radius_m", wrist.get("radius_m", 0.05))
        if not radius > 0:
            raise self.fail(f"{key}.wrist.radius_m", f"must be > 0 [m], got {radius:g}")
        seed = wrist.get("seed", 7)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise self.fail(f"{key}.wrist.seed", f"expected a non-negative integer or null, got {seed!r}")
        pose = self.pose(f"{key}.wrist.pose", wrist.get("pose"))
        enc = value.get("encoders") or {}
        if not isinstance(enc, dict):
            raise self.fail(f"{key}.encoders", "expected a mapping")
        self.allowed_keys(f"{key}.encoders", enc, {"counts_per_rev", "coupling"})
        cpr = self.number(f"{key}.encoders.counts_per_rev", enc.get("counts_per_rev", 65536))
        if cpr != int(cpr) or cpr < 1:
            raise self.fail(f"{key}.encoders.counts_per_rev", f"expected a positive integer, got {cpr:g}")
        coupling = self.coupling(f"{key}.encoders.coupling", enc.get("coupling"), dof)
        wrist_sheet = WristSensorSheet.manufactured(WRIST_GAUGES, radius, seed, pose)
        return SensorSheet(wrist_sheet, EncoderSheet(int(cpr), coupling))

    def coupling(self, key: str, value: Any, dof: int) -> tuple[tuple[float, ...], ...] | None:
        """An N x N actuator-to-joint coupling matrix (None: independent joints), invertible."""
        if value is None:
            return None
        if not isinstance(value, list) or len(value) != dof:
            raise self.fail(key, f"expected {dof} rows of {dof} numbers (joints x motors)")
        rows = tuple(tuple(self.vector(f"{key}[{i}]", row, dof)) for i, row in enumerate(value))
        condition = float(np.linalg.cond(np.array(rows)))
        if not condition < MAX_COUPLING_CONDITION:
            raise self.fail(key, f"must be invertible (condition number {condition:.3g}): every joint needs a motor")
        return rows

    def link(self, key: str, row: Any, convention: str = "standard") -> Link:
        """One link row of ``convention``; every problem of the row at once (a ConfigErrors for several)."""
        if not isinstance(row, dict):
            raise self.fail(key, "expected a mapping")
        errors: list[ConfigError] = []

        def checked(f: Any, *args: Any, default: Any = None) -> Any:
            try:
                return f(*args)
            except ConfigError as exc:
                errors.append(exc)
                return default

        params = LINK_PARAMETERS[convention]
        allowed = {
            "joint", *params, "limits", "mass", "com", "inertia", "motor", "velocity_limit", "acceleration_limit",
        }  # fmt: skip
        checked(self.allowed_keys, key, row, allowed)
        errors += [self.fail(f"{key}.{k}", "missing (required)") for k in ("joint", *params) if k not in row]
        joint = checked(self.choice, f"{key}.joint", row["joint"], JOINT_TYPES) if "joint" in row else None
        if convention == "whitney_lozinski" and joint == "prismatic":
            errors.append(self.fail(f"{key}.joint", "a Whitney-Lozinski link is revolute (about the previous y axis)"))
        dh = {k: checked(self.number, f"{key}.{k}", row[k], default=0.0) for k in params if k in row}
        limits = None
        if row.get("limits") is not None:
            pair = checked(self.vector, f"{key}.limits", row["limits"], 2)
            if pair is not None and not pair[0] < pair[1]:
                errors.append(self.fail(f"{key}.limits", f"lower limit {pair[0]} must be below upper limit {pair[1]}"))
            elif pair is not None:
                limits = (pair[0], pair[1])
        mass = checked(self.number, f"{key}.mass", row.get("mass", 0.0), default=0.0)
        if mass < 0:
            errors.append(self.fail(f"{key}.mass", f"must be >= 0, got {mass}"))
        com = checked(self.vector, f"{key}.com", row.get("com", [0, 0, 0]), 3, default=[0.0, 0.0, 0.0])
        inertia = checked(self.vector, f"{key}.inertia", row.get("inertia", [0] * 6), 6, default=[0.0] * 6)
        if np.linalg.eigvalsh(_inertia_matrix(tuple(inertia))).min() < -1e-12:
            errors.append(self.fail(f"{key}.inertia", f"inertia tensor {inertia} is not positive semi-definite"))
        motor = checked(self.motor, f"{key}.motor", row.get("motor"), default=Motor())
        rate_limits: list[float | None] = []
        for k in ("velocity_limit", "acceleration_limit"):
            x = checked(self.number, f"{key}.{k}", row[k]) if row.get(k) is not None else None
            if x is not None and not x > 0:
                errors.append(self.fail(f"{key}.{k}", f"must be > 0, got {x:g}"))
            rate_limits.append(x)
        raise_all(errors)
        assert joint is not None  # (a missing or bad joint is one of the errors)
        w = None
        if convention == "whitney_lozinski":
            w = (dh["y"], dh["z"], dh["phi"], dh["omega"], dh["psi"])
        return Link(
            joint=joint,
            a=dh.get("a", 0.0),
            alpha=dh.get("alpha", 0.0),
            d=dh.get("d", 0.0),
            theta=dh["theta"],
            w=w,
            limits=limits,
            mass=mass,
            com=(com[0], com[1], com[2]),
            inertia=(inertia[0], inertia[1], inertia[2], inertia[3], inertia[4], inertia[5]),
            motor=motor,
            velocity_limit=rate_limits[0],
            acceleration_limit=rate_limits[1],
        )

    def motor(self, key: str, value: Any) -> Motor:
        if value is None:
            return Motor()
        if not isinstance(value, dict):
            raise self.fail(key, "expected a mapping")
        self.allowed_keys(key, value, {"inertia", "gear_ratio", "viscous", "coulomb", "torque_limit"})
        gear = self.number(f"{key}.gear_ratio", value.get("gear_ratio", 1.0))
        if gear == 0:
            raise self.fail(f"{key}.gear_ratio", "must not be 0")
        coulomb = self.vector(f"{key}.coulomb", value.get("coulomb", [0.0, 0.0]), 2)
        if coulomb[0] < 0 or coulomb[1] > 0:
            raise self.fail(f"{key}.coulomb", f"expected [T_c+ >= 0, T_c- <= 0], got {coulomb}")
        limit = (
            self.number(f"{key}.torque_limit", value.get("torque_limit", math.inf))
            if value.get("torque_limit") is not None
            else math.inf
        )
        if limit <= 0:
            raise self.fail(f"{key}.torque_limit", f"must be > 0 [N m], got {limit}")
        inertia = self.number(f"{key}.inertia", value.get("inertia", 0.0))
        viscous = self.number(f"{key}.viscous", value.get("viscous", 0.0))
        for k, x in (("inertia", inertia), ("viscous", viscous)):
            if x < 0:
                raise self.fail(f"{key}.{k}", f"must be >= 0, got {x}")
        return Motor(inertia, gear, viscous, (coulomb[0], coulomb[1]), limit)
