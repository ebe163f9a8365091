"""What the simulated arm can touch: objects of the plant's world and the tool tip that presses on them.

``plant.environment`` in the run config lists fixed objects in the world frame::

    plant:
      tool_tip_radius_m: 0.01          # a sphere at the tool point, the only part of the arm that touches
      environment:
        - name: table
          box: [0.6, 0.6, 0.05]        # full sizes [m] (or sphere: radius [m])
          pose: {xyz: [0.5, 0.0, 0.2], rpy: [0, 0, 0]}   # the object's centre in the world frame
          solref: [-50000, -400]       # MuJoCo's contact reference: negative = direct stiffness, damping
          solimp: [0.95, 0.99, 0.001]  # optional: MuJoCo's impedance (d0, d_width, width [m])
          friction: 0.3                # sliding friction coefficient
          solreffriction: [-10, -6]   # optional: the friction's own reference (elliptic cones)

Contact is between the tool tip and each object only (explicit MuJoCo contact pairs; every other geom of
the plant stays collision-free), with the object's ``solref``, ``solimp`` and friction. In MuJoCo's direct
form (negative ``solref``) stiffness and damping are reference accelerations per metre and per metre per
second, so the surface's stiffness in N/m depends on the effective mass of the arm at the contact; the run
summary's ``force.surface_stiffness_n_m`` reports it as measured (contact force over penetration).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from nasrem.errors import ConfigError, raise_all

#: The plant's name of the tool-tip geom (the arm node finds the contacts on it by this name).
TOOL_TIP_GEOM = "nasrem_tool_tip"
ENVIRONMENT_PREFIX = "nasrem_env_"
DEFAULT_SOLIMP = (0.95, 0.99, 0.001)
DEFAULT_SOLREFFRICTION = (-10.0, -6.0)
SHAPES = ("box", "sphere")


@dataclass(frozen=True)
class EnvironmentObject:
    """A fixed object of the plant's world: shape, size [m], pose in the world frame, contact parameters."""

    name: str
    shape: str  # box | sphere
    size: tuple[float, ...]  # box: full sizes (x, y, z); sphere: (radius,)
    T_world: np.ndarray
    solref: tuple[float, float] = (-5.0e4, -400.0)
    solimp: tuple[float, float, float] = DEFAULT_SOLIMP
    friction: float = 0.3
    solreffriction: tuple[float, float] = DEFAULT_SOLREFFRICTION

    @property
    def mujoco_size(self) -> list[float]:
        """MuJoCo's size: half sizes for a box, the radius for a sphere."""
        return [s / 2.0 for s in self.size] if self.shape == "box" else [self.size[0]]

    def as_dict(self) -> dict[str, Any]:
        """The object as the viewer logs it (shape, size, pose)."""
        return {"name": self.name, "shape": self.shape, "size": list(self.size), "T_world": self.T_world.tolist()}


def _vector(key: str, value: Any, n: int, positive: bool = False) -> list[float]:
    ok = isinstance(value, list | tuple) and len(value) == n
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) for v in value)
    if not ok:
        raise ConfigError(key, f"expected a list of {n} numbers, got {value!r}")
    if positive and not all(v > 0 for v in value):
        raise ConfigError(key, f"expected positive sizes [m], got {value!r}")
    return [float(v) for v in value]


def parse_environment(value: Any, key: str = "plant.environment") -> tuple[EnvironmentObject, ...]:
    """The objects of ``plant.environment`` (every problem named by its key, all at once)."""
    from nasrem.description.robot_description import pose_from_xyz_rpy

    if value is None:
        return ()
    if not isinstance(value, list):
        raise ConfigError(key, "expected a list of objects [{name, box | sphere, pose, solref, solimp, friction}]")
    objects: list[EnvironmentObject] = []
    errors: list[ConfigError] = []
    names: set[str] = set()
    for i, item in enumerate(value):
        k = f"{key}[{i}]"
        try:
            if not isinstance(item, dict):
                raise ConfigError(k, "expected a mapping")
            allowed = {"name", "box", "sphere", "pose", "solref", "solimp", "friction", "solreffriction"}
            unknown = sorted(set(item) - allowed)
            if unknown:
                raise ConfigError(f"{k}.{unknown[0]}", f"unknown key; allowed: {', '.join(sorted(allowed))}")
            shapes = [s for s in SHAPES if s in item]
            if len(shapes) != 1:
                raise ConfigError(k, "give exactly one shape: box: [x, y, z] (full sizes, m) or sphere: radius (m)")
            shape = shapes[0]
            if shape == "box":
                size = tuple(_vector(f"{k}.box", item["box"], 3, positive=True))
            else:
                size = tuple(_vector(f"{k}.sphere", [item["sphere"]], 1, positive=True))
            name = str(item.get("name", f"object{i + 1}"))
            if name in names:
                raise ConfigError(f"{k}.name", f"{name!r} is used twice")
            names.add(name)
            pose = item.get("pose") or {}
            if not isinstance(pose, dict) or set(pose) - {"xyz", "rpy"}:
                raise ConfigError(f"{k}.pose", "expected {xyz: [m], rpy: [rad]}")
            xyz = _vector(f"{k}.pose.xyz", pose.get("xyz", [0, 0, 0]), 3)
            rpy = _vector(f"{k}.pose.rpy", pose.get("rpy", [0, 0, 0]), 3)
            solref = _vector(f"{k}.solref", item.get("solref", [-5.0e4, -400.0]), 2)
            if (solref[0] < 0) != (solref[1] < 0) or solref[0] == 0:
                raise ConfigError(
                    f"{k}.solref",
                    f"expected [-stiffness, -damping] (direct form) or [timeconst > 0, dampratio], got {solref}",
                )
            solimp = _vector(f"{k}.solimp", item.get("solimp", list(DEFAULT_SOLIMP)), 3)
            if not (0.0 < solimp[0] < 1.0 and 0.0 < solimp[1] < 1.0 and solimp[2] > 0):
                raise ConfigError(f"{k}.solimp", f"expected [d0, d_width in (0, 1), width > 0 m], got {solimp}")
            solreffriction = _vector(f"{k}.solreffriction", item.get("solreffriction", list(DEFAULT_SOLREFFRICTION)), 2)
            friction = _vector(f"{k}.friction", [item.get("friction", 0.3)], 1)[0]
            if friction < 0:
                raise ConfigError(f"{k}.friction", f"must be >= 0, got {friction:g}")
            objects.append(
                EnvironmentObject(
                    name,
                    shape,
                    size,
                    pose_from_xyz_rpy(np.array(xyz), np.array(rpy)),
                    (solref[0], solref[1]),
                    (solimp[0], solimp[1], solimp[2]),
                    friction,
                    (solreffriction[0], solreffriction[1]),
                )
            )
        except ConfigError as exc:
            errors.append(exc)
    raise_all(errors)
    return tuple(objects)


def add_environment(
    spec: mujoco.MjSpec, tool: mujoco.MjsBody, objects: tuple[EnvironmentObject, ...], tip_radius_m: float
) -> None:
    """Put the objects into the plant's world and a tool-tip sphere at the tool point, with one contact
    pair each (the tip against the object, the object's parameters). Nothing is added for no objects."""
    if not objects:
        return
    from nasrem.description.mjcf import _quat_wxyz

    # Elliptic friction cones, with the friction's own (softer) reference: with the pyramidal cone, or
    # with the stiff normal reference for friction too, a tool sliding at 0.1 m/s hops on the surface
    # (a point mass under 20 N: contact force 118 +- 61 N, 21 % of steps without contact; elliptic with
    # solreffriction [-1000, -50]: 118 +- 0.00 N).
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC

    tip = tool.add_geom(name=TOOL_TIP_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[tip_radius_m, 0, 0])
    tip.contype = 0
    tip.conaffinity = 0
    tip.rgba = [0.9, 0.5, 0.1, 1.0]
    tip.mass = 0.0  # the tool body's inertial is explicit; the tip adds no mass
    for obj in objects:
        g = spec.worldbody.add_geom(
            name=ENVIRONMENT_PREFIX + obj.name,
            type=mujoco.mjtGeom.mjGEOM_BOX if obj.shape == "box" else mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[*obj.mujoco_size, 0.0, 0.0][:3],
            pos=obj.T_world[:3, 3],
            quat=_quat_wxyz(obj.T_world[:3, :3]),
        )
        g.contype = 0
        g.conaffinity = 0
        g.rgba = [0.55, 0.45, 0.35, 1.0]
        pair = spec.add_pair(geomname1=TOOL_TIP_GEOM, geomname2=g.name)
        pair.condim = 3
        pair.solref = list(obj.solref)
        pair.solimp = [*obj.solimp, 0.5, 2.0]
        pair.friction = [obj.friction, obj.friction, 0.005, 1e-4, 1e-4]
        pair.solreffriction = list(obj.solreffriction)
