"""What validating a run configuration needs to know of its robot (joint count, limits, joint kinds, whether it
has dynamics), and the checks against it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from nasrem.config.schema import DYNAMICS_TERMS, MODEL_FREE_ALGORITHMS
from nasrem.errors import ConfigError


@dataclass(frozen=True)
class RobotFacts:
    """What validation checks against the robot: joints, position limits, whether it has dynamics.

    ``lower`` / ``upper`` [rad | m] hold None where a joint has no limit; a field that is None is not
    known and not checked (a bare joint count, as a caller may give). ``massless`` lists the links
    (1-based) without mass: the reason a robot has no dynamics.
    """

    dof: int
    name: str = ""
    lower: tuple[float | None, ...] | None = None
    upper: tuple[float | None, ...] | None = None
    prismatic: tuple[bool, ...] | None = None
    has_dynamics: bool | None = None
    massless: tuple[int, ...] = ()
    velocity_limits: tuple[float, ...] | None = None  # [rad/s | m/s]
    acceleration_limits: tuple[float, ...] | None = None  # [rad/s² | m/s²]
    joint_names: tuple[str, ...] | None = None
    spherical_wrist: bool | None = None  # the last three joint axes meet (a 6-joint arm)

    def as_dict(self) -> dict[str, Any]:
        """JSON-serialisable (the validated config carries it as ``robot_facts``)."""
        return {
            "dof": self.dof,
            "name": self.name,
            "lower": None if self.lower is None else list(self.lower),
            "upper": None if self.upper is None else list(self.upper),
            "prismatic": None if self.prismatic is None else list(self.prismatic),
            "has_dynamics": self.has_dynamics,
            "massless": list(self.massless),
            "velocity_limits": None if self.velocity_limits is None else list(self.velocity_limits),
            "acceleration_limits": None if self.acceleration_limits is None else list(self.acceleration_limits),
            "joint_names": None if self.joint_names is None else list(self.joint_names),
            "spherical_wrist": self.spherical_wrist,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RobotFacts:
        def opt(k: str) -> tuple[Any, ...] | None:
            return None if d.get(k) is None else tuple(d[k])

        return cls(
            int(d["dof"]),
            str(d.get("name", "")),
            opt("lower"),
            opt("upper"),
            opt("prismatic"),
            d.get("has_dynamics"),
            tuple(d.get("massless") or ()),
            opt("velocity_limits"),
            opt("acceleration_limits"),
            opt("joint_names"),
            d.get("spherical_wrist"),
        )


def _check_against_robot(cfg: dict[str, Any], facts: RobotFacts) -> None:
    """Joint positions within the joint limits; no law that reads the dynamics on a robot without them."""
    td = cfg["td"]
    robot = f"robot {facts.name}" if facts.name else "the robot"
    if facts.has_dynamics is False:
        links = ", ".join(map(str, facts.massless))
        why = f" (no mass on link{'s' if len(facts.massless) > 1 else ''} {links})" if links else ""
        fix = f"use {' or '.join(MODEL_FREE_ALGORITHMS)} (model-free), or give every link mass, com and inertia"
        alg = td["servo_algorithm"]
        if alg not in MODEL_FREE_ALGORITHMS:
            raise ConfigError(
                "td.servo_algorithm",
                f"{alg} reads {DYNAMICS_TERMS[alg]} of the arm's dynamics, but {robot} has none{why}; {fix}",
            )
        if cfg["wm"]["payload"]["estimate"]:
            raise ConfigError(
                "wm.payload.estimate", f"the payload estimate needs the arm's dynamics, but {robot} has none{why}"
            )
    positions: list[tuple[str, list[float]]] = []
    if td["trajectory"]["space"] == "joint":
        positions += [(f"td.trajectory.waypoints[{i}]", wp) for i, wp in enumerate(td["trajectory"]["waypoints"])]
    for key, q in (("plant.initial_q", cfg["plant"]["initial_q"]), ("td.posture", td["posture"])):
        if q is not None:
            positions.append((key, q))
    if facts.lower is not None and facts.upper is not None:
        for key, q in positions:
            for j, (x, lo, hi) in enumerate(zip(q, facts.lower, facts.upper, strict=True)):
                if (lo is not None and x < lo) or (hi is not None and x > hi):
                    unit = "m" if facts.prismatic and facts.prismatic[j] else "rad"
                    bounds = f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
                    raise ConfigError(
                        key, f"joint {j + 1} at {x:g} {unit} is outside its limits {bounds} {unit} ({robot})"
                    )


def robot_facts(name: str | dict[str, Any]) -> RobotFacts:
    """The facts validation checks, from the robot's description (YAML, URDF, MJCF or an overlay)."""
    from nasrem.description.robot_description import RobotDescription

    def bound(x: float) -> float | None:
        return float(x) if math.isfinite(x) and abs(x) < 1e9 else None  # Pinocchio's "no limit": ±1e9

    desc = RobotDescription.load(name)
    lo, hi = desc.position_limits()
    return RobotFacts(
        desc.dof,
        desc.name,
        tuple(bound(x) for x in lo),
        tuple(bound(x) for x in hi),
        tuple(bool(p) for p in desc.is_prismatic()),
        desc.has_dynamics,
        tuple(i + 1 for i, lk in enumerate(desc.links) if not lk.mass > 0),
        tuple(float(x) for x in desc.velocity_limits()),
        tuple(float(x) for x in desc.acceleration_limits()),
        tuple(desc.joint_names()),
        desc.dof == 6 and desc.wrist_centre() is not None,
    )
