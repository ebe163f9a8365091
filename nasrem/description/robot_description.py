"""The robot description: one YAML file per robot gives both the world model and the simulated arm.

The format is part of the public API (documented in the README and ``robots/README.md``)::

    name: puma560
    convention: standard          # required: standard (Paul) or modified (Craig)
    gravity: [0, 0, -9.81]        # optional, [m/s^2] in the world frame
    base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}   # optional; T_w: pose of the robot base in the world frame
    tool: {xyz: [0, 0, 0], rpy: [0, 0, 0]}   # optional; T_ee: tool frame in the last link frame
    # the tool may also carry its own mass, beyond the wrist sensor (both the model and the plant carry it):
    # tool: {xyz: [0, 0, 0.1], rpy: [0, 0, 0], mass: 0.5, com: [0, 0, -0.03], inertia: [Ixx, Iyy, Izz, Ixy, Iyz, Ixz]}
    links:
      - joint: revolute           # or: prismatic
        a: 0.0                    # [m]
        alpha: 1.5707963          # [rad]
        d: 0.6718                 # [m]; offset of the joint variable for a prismatic joint
        theta: 0.0                # [rad]; offset of the joint variable for a revolute joint
        limits: [-2.79, 2.79]     # optional, [rad] or [m]
        mass: 0.0                 # [kg], optional
        com: [0, 0, 0]            # [m] in link frame i, optional
        inertia: [0, 0.35, 0, 0, 0, 0]   # Ixx Iyy Izz Ixy Iyz Ixz about the COM, frame-i axes
        motor: {inertia: 200e-6, gear_ratio: -62.61, viscous: 1.48e-3, coulomb: [0.395, -0.435],
                torque_limit: 100.0}
    sensors:                      # optional: the sensor data sheet (nasrem.description.sensors)
      wrist: {gauges: 8, radius_m: 0.05, seed: 7, pose: {xyz: [0, 0, 0], rpy: [0, 0, 0]}}
      encoders: {counts_per_rev: 65536, coupling: null}   # coupling: N x N actuator-to-joint C (fig. 6)

rpy is roll-pitch-yaw about fixed axes, R = Rz(yaw) Ry(pitch) Rx(roll).

Frames. This module turns the DH table into the frames every consumer shares: for joint i (0-based
here, 1-based in the note) ``joint_placement(i)`` is the pose of joint i's frame (its z axis is the
joint axis, at zero joint value) in joint i-1's frame (for i = 0: in the world frame, so it includes
T_w); ``link_in_joint(i)`` is DH link frame i in joint i's frame (where the link's centre of mass and
inertia are given); ``tool_in_last_joint()`` is the tool frame in the last joint's frame.

- standard DH (Paul 1981), A_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i): joint i moves about z_{i-1}, so its
  frame is DH frame i-1 and link frame i sits at the distal end: link_in_joint(i) = Rz(θ0) Tz(d) Tx(a) Rx(α).
- modified DH (Craig 1986, printed in §5.1 of the note), A_i = Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i) Tz(d_i):
  joint i's frame is link frame i: link_in_joint(i) = I.
- Whitney–Lozinski (§5.1), W_i = Ry(θ_i) Tr(0, y_i, z_i) Rz(φ_i) Ry(Ω_i) Rx(Ψ_i), rows
  ``{joint: revolute, theta, y, z, phi, omega, psi}``: joint i turns about the y axis of link frame i-1,
  so its frame is link frame i-1 turned by Rx(-π/2) (z onto y), and link frame i sits in it at
  Rx(π/2) Ry(θ_i) Tr(0, y_i, z_i) Rz(φ_i) Ry(Ω_i) Rx(Ψ_i). ``base`` is link frame 0 in the world.

Actuators are reflected to the joint as in ``robot-parameters.md``: armature J_m G², viscous B G²,
Coulomb |G| T_c; the friction torque opposes motion, τ_f(q̇) = -(B G² q̇ + |G| T_c(sign q̇)), zero at q̇ = 0.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nasrem.description.sensors import SensorSheet
from nasrem.errors import ConfigError, ConfigErrors, RobotNotFound, raise_all
from nasrem.yaml_file import read_yaml

ROBOTS_DIR = Path(__file__).resolve().parents[2] / "robots"
#: Of a YAML description (a URDF or MJCF chain is "frames").
CONVENTIONS = ("standard", "modified", "whitney_lozinski")
#: The link parameters of each convention (a joint's variable adds to theta).
LINK_PARAMETERS = {
    "standard": ("a", "alpha", "d", "theta"),
    "modified": ("a", "alpha", "d", "theta"),
    "whitney_lozinski": ("theta", "y", "z", "phi", "omega", "psi"),
}
#: The largest condition number of an encoder coupling matrix (as nasrem.wm.actuators accepts).
MAX_COUPLING_CONDITION = 1e8
#: Joint speed and acceleration limits where a description gives none (revolute, prismatic).
DEFAULT_VELOCITY_LIMIT = (3.0, 1.0)  # [rad/s], [m/s]
DEFAULT_ACCELERATION_LIMIT = (20.0, 5.0)  # [rad/s²], [m/s²]
JOINT_TYPES = ("revolute", "prismatic")
#: File suffixes that make a robot argument a path (anything else may be a shipped robot's name).
ROBOT_SUFFIXES = (".yaml", ".yml", ".urdf", ".xml", ".mjcf")


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    T = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def _trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def pose_from_xyz_rpy(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """4x4 pose from a translation [m] and roll-pitch-yaw [rad] about fixed axes (R = Rz Ry Rx)."""
    T = _rot("z", rpy[2]) @ _rot("y", rpy[1]) @ _rot("x", rpy[0])
    T[:3, 3] = xyz
    return T


def xyz_rpy_from_pose(T: np.ndarray) -> tuple[list[float], list[float]]:
    """Translation [m] and roll-pitch-yaw [rad] of a 4x4 pose (the inverse of :func:`pose_from_xyz_rpy`;
    at pitch ±π/2 the roll is taken as 0)."""
    R = T[:3, :3]
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:
        roll, yaw = 0.0, math.atan2(-R[0, 1], R[1, 1])
    else:
        roll, yaw = math.atan2(R[2, 1], R[2, 2]), math.atan2(R[1, 0], R[0, 0])
    return [float(x) for x in T[:3, 3]], [roll, pitch, yaw]


@dataclass(frozen=True)
class Motor:
    """An actuator on the motor side (``robot-parameters.md``): J_m [kg m²], G, B [N m s/rad], T_c [N m]."""

    inertia: float = 0.0
    gear_ratio: float = 1.0
    viscous: float = 0.0
    coulomb: tuple[float, float] = (0.0, 0.0)  # for positive / negative velocity, motor side
    torque_limit: float = math.inf  # [N m] at the joint


@dataclass(frozen=True)
class ToolInertial:
    """The tool's own body, between the wrist sensor and the tool point: mass [kg], centre of mass [m] in
    the tool frame, inertia [kg m²] about the centre of mass in tool axes (Ixx Iyy Izz Ixy Iyz Ixz).

    The world model adds it to the last link; the plant gives it to the body the wrist sensor carries,
    so the sensor reads its weight (World Modeling compensates it, :mod:`nasrem.wm.contact_wrench`)."""

    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def inertia_matrix(self) -> np.ndarray:
        """3x3 inertia about the centre of mass, tool axes [kg m²]."""
        return _inertia_matrix(self.inertia)

    @property
    def body_inertia(self) -> np.ndarray:
        """The inertia the tool's body has in the model and the plant alike [kg m²]: the given one, or for a
        tool given a mass and no inertia a near point mass of 1e-6 m kg m² on each axis (MuJoCo needs a
        positive inertia for a body with mass)."""
        return self.inertia_matrix if any(self.inertia) else np.eye(3) * 1e-6 * self.mass


def _inertia_matrix(v: tuple[float, ...]) -> np.ndarray:
    ixx, iyy, izz, ixy, iyz, ixz = v
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@dataclass(frozen=True)
class Link:
    """One row of the DH table plus the link's inertial parameters (frame i of the table)."""

    joint: str
    a: float
    alpha: float
    d: float
    theta: float
    limits: tuple[float, float] | None = None
    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    motor: Motor = field(default_factory=Motor)
    #: ``whitney_lozinski`` convention: (y, z, phi, omega, psi) [m, m, rad, rad, rad] (theta is ``theta``).
    w: tuple[float, float, float, float, float] | None = None
    #: ``frames`` convention (a URDF or MJCF chain): this joint's frame in the previous joint's frame
    #: (the first: in the base frame), its z axis the joint axis; com and inertia are in it.
    placement: np.ndarray | None = None
    #: The joint's name in its file (None: ``joint<i>``).
    name: str | None = None
    velocity_limit: float | None = None  # [rad/s | m/s]; None: DEFAULT_VELOCITY_LIMIT
    acceleration_limit: float | None = None  # [rad/s² | m/s²]; None: DEFAULT_ACCELERATION_LIMIT

    @property
    def inertia_matrix(self) -> np.ndarray:
        """3x3 inertia about the centre of mass, frame-i axes [kg m²]."""
        return _inertia_matrix(self.inertia)


@dataclass(frozen=True)
class RobotDescription:
    """A validated robot description; see the module docstring for the format and frames."""

    name: str
    convention: str
    links: tuple[Link, ...]
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    T_world_base: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_flange_tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    tool_inertial: ToolInertial = field(default_factory=ToolInertial)
    sensors: SensorSheet = field(default_factory=SensorSheet)
    source: str = "<memory>"
    #: A URDF or MJCF robot (:mod:`nasrem.description.robot_file`): the file, its kind (urdf | mjcf),
    #: the chain's tip link, the tool in the tip link's frame, the joints locked off the chain.
    file: str | None = None
    file_kind: str | None = None
    tip_link: str | None = None
    tool_in_tip: np.ndarray = field(default_factory=lambda: np.eye(4))
    locked: tuple[tuple[str, float], ...] = ()
    #: The chain joints whose motor the overlay gives (the plant takes their armature and friction from
    #: it; for the others, MuJoCo's reading of the file stands).
    motors_given: tuple[str, ...] = ()
    #: What was chosen or defaulted for the user (printed at the start of a run).
    notes: tuple[str, ...] = ()

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def load(cls, name_or_path: str | Path | dict[str, Any]) -> RobotDescription:
        """Load a shipped robot by name (``robots/<name>/<name>.yaml``), a description (YAML, URDF,
        MJCF, or a YAML overlay with ``file:``) by path, or a ``robot: {file: ...}`` mapping."""
        if isinstance(name_or_path, dict) and "description" in name_or_path:
            return cls._with_tool(name_or_path)
        if isinstance(name_or_path, dict):  # robot: {file: ..., tip_link: ...} in a run config
            from nasrem.description.robot_file import load_file_description, spec_from_mapping

            spec = spec_from_mapping(name_or_path, Path.cwd(), "<run config>")
            return load_file_description(spec, "<run config>")
        path = resolve_robot_path(name_or_path)
        from nasrem.description.robot_file import RobotFileSpec, is_robot_file, load_file_description, spec_from_mapping

        if is_robot_file(path):
            return load_file_description(RobotFileSpec(path), str(path))
        data = read_yaml(path)
        if isinstance(data, dict) and "file" in data:  # an overlay: the arm's URDF/MJCF plus what it lacks
            return load_file_description(spec_from_mapping(data, path.parent, str(path), key=""), str(path))
        return cls.from_dict(data, source=str(path))

    @classmethod
    def _with_tool(cls, data: dict[str, Any]) -> RobotDescription:
        """``robot: {description: <shipped name or YAML path>, tool: {...}, sensors: {...}}``: a robot
        description with the run's own tool (frame and body) and sensor data sheet in place of its own."""
        from nasrem.description.description_reader import DescriptionReader

        v = DescriptionReader("<run config>")
        v.allowed_keys("robot", data, {"description", "tool", "sensors"})
        base = cls.load(v.string("robot.description", data["description"]))
        if base.file is not None:
            raise v.fail("robot.description", "a URDF or MJCF robot takes its tool in robot: {file: ..., tool: ...}")
        changes: dict[str, Any] = {}
        if "tool" in data:
            changes["T_flange_tool"], changes["tool_inertial"] = v.tool("robot.tool", data["tool"])
        if "sensors" in data:
            changes["sensors"] = v.sensors("robot.sensors", data["sensors"], base.dof)
        return dataclasses.replace(base, **changes)

    @classmethod
    def from_dict(cls, data: Any, source: str = "<memory>") -> RobotDescription:
        """Validate a parsed YAML mapping; raises :class:`ConfigError` naming the key at fault."""
        from nasrem.description.description_reader import DescriptionReader

        v = DescriptionReader(source)
        if not isinstance(data, dict):
            raise ConfigError("", "a robot description must be a mapping", source)
        # Every problem of the file at once (each key checked on its own; a new robot is written once).
        errors: list[ConfigError] = []

        def checked(f: Any, *args: Any) -> Any:
            try:
                return f(*args)
            except ConfigErrors as exc:  # (a link's several problems: each its own line)
                errors.extend(exc.errors)
                return None
            except ConfigError as exc:
                errors.append(exc)
                return None

        checked(v.allowed_keys, "", data, {"name", "convention", "gravity", "base", "tool", "links", "sensors"})
        name = checked(v.string, "name", data.get("name"))
        if "convention" not in data:  # the same rows are different arms in the two conventions
            errors.append(v.fail("convention", f"missing (required): one of {', '.join(CONVENTIONS)}"))
        else:
            checked(v.choice, "convention", data["convention"], CONVENTIONS)
        gravity = checked(v.vector, "gravity", data.get("gravity", [0.0, 0.0, -9.81]), 3)
        T_w = checked(v.pose, "base", data.get("base"))
        tool = checked(v.tool, "tool", data.get("tool"))
        T_ee, tool_inertial = tool if tool is not None else (np.eye(4), ToolInertial())
        raw_links = data.get("links")
        if not isinstance(raw_links, list) or not raw_links:
            errors.append(ConfigError("links", "must be a non-empty list of links", source))
            raw_links = []
        convention_given = data.get("convention") if data.get("convention") in CONVENTIONS else "standard"
        links = tuple(checked(v.link, f"links[{i}]", row, convention_given) for i, row in enumerate(raw_links))
        sensors = checked(v.sensors, "sensors", data.get("sensors"), len(raw_links))
        raise_all(errors)
        convention = str(data["convention"])
        notes = []
        for what, attr, default, unit in (
            ("velocity", "velocity_limit", DEFAULT_VELOCITY_LIMIT, "/s"),
            ("acceleration", "acceleration_limit", DEFAULT_ACCELERATION_LIMIT, "/s²"),
        ):
            missing = [i + 1 for i, lk in enumerate(links) if getattr(lk, attr) is None]
            if missing:
                notes.append(
                    f"{what} limits {default[0]:g} rad{unit} ({default[1]:g} m{unit} prismatic) (defaults) "
                    f"for joints {', '.join(map(str, missing))}"
                )
        return cls(
            name=name,
            convention=convention,
            links=links,
            gravity=(gravity[0], gravity[1], gravity[2]),
            T_world_base=T_w,
            T_flange_tool=T_ee,
            tool_inertial=tool_inertial,
            sensors=sensors,
            source=source,
            notes=tuple(notes),
        )

    # ---- sizes and per-joint arrays -----------------------------------------------------------
    @property
    def dof(self) -> int:
        return len(self.links)

    @property
    def has_dynamics(self) -> bool:
        """True when every link carries a mass (with its centre of mass and inertia): the model-based
        control laws need A, C and g, which are zero for a massless arm."""
        return all(lk.mass > 0 for lk in self.links)

    def joint_names(self) -> list[str]:
        return [lk.name or f"joint{i + 1}" for i, lk in enumerate(self.links)]

    def velocity_limits(self) -> np.ndarray:
        """Joint speed limits [rad/s or m/s] (DEFAULT_VELOCITY_LIMIT where the description gives none)."""
        return np.array([_limit(lk.velocity_limit, DEFAULT_VELOCITY_LIMIT, lk.joint) for lk in self.links])

    def acceleration_limits(self) -> np.ndarray:
        """Joint acceleration limits [rad/s² or m/s²] (DEFAULT_ACCELERATION_LIMIT where none is given)."""
        return np.array([_limit(lk.acceleration_limit, DEFAULT_ACCELERATION_LIMIT, lk.joint) for lk in self.links])

    def link_names(self) -> list[str]:
        return [f"link{i + 1}" for i in range(self.dof)]

    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits [rad or m]; ±inf where none is given."""
        lo = np.array([lk.limits[0] if lk.limits else -np.inf for lk in self.links])
        hi = np.array([lk.limits[1] if lk.limits else np.inf for lk in self.links])
        return lo, hi

    def armature(self) -> np.ndarray:
        """Rotor inertia reflected to the joints, J_m G² [kg m²]."""
        return np.array([lk.motor.inertia * lk.motor.gear_ratio**2 for lk in self.links])

    def viscous_friction(self) -> np.ndarray:
        """Viscous friction at the joints, B G² [N m s/rad]."""
        return np.array([lk.motor.viscous * lk.motor.gear_ratio**2 for lk in self.links])

    def coulomb_friction(self) -> tuple[np.ndarray, np.ndarray]:
        """Coulomb friction at the joints |G| T_c for positive and negative velocity [N m]."""
        g = np.array([abs(lk.motor.gear_ratio) for lk in self.links])
        pos = np.array([lk.motor.coulomb[0] for lk in self.links])
        neg = np.array([lk.motor.coulomb[1] for lk in self.links])
        return g * pos, g * neg

    def torque_limits(self) -> np.ndarray:
        """Actuator torque limits at the joints [N m] (inf where the description gives none)."""
        return np.array([lk.motor.torque_limit for lk in self.links])

    def is_prismatic(self) -> np.ndarray:
        return np.array([lk.joint == "prismatic" for lk in self.links])

    # ---- frames (shared by the Pinocchio model, the MJCF and the URDF) -------------------------
    def _dh_distal(self, lk: Link) -> np.ndarray:
        """Standard DH: link frame i in joint i's frame at zero joint value."""
        return _rot("z", lk.theta) @ _trans(0, 0, lk.d) @ _trans(lk.a, 0, 0) @ _rot("x", lk.alpha)

    def _wl_link(self, lk: Link) -> np.ndarray:
        """Whitney–Lozinski: link frame i in joint i's frame at zero joint value (module docstring)."""
        assert lk.w is not None
        y, z, phi, omega, psi = lk.w
        M = _trans(0.0, y, z) @ _rot("z", phi) @ _rot("y", omega) @ _rot("x", psi)
        return _rot("x", math.pi / 2) @ _rot("y", lk.theta) @ M

    def joint_placement(self, i: int) -> np.ndarray:
        """Pose of joint i's frame in joint i-1's frame (joint 0: in the world frame), 4x4."""
        lk = self.links[i]
        if self.convention == "whitney_lozinski":
            parent = self.T_world_base if i == 0 else self._wl_link(self.links[i - 1])
            return parent @ _rot("x", -math.pi / 2)
        if self.convention == "frames":
            assert lk.placement is not None
            return self.T_world_base @ lk.placement if i == 0 else lk.placement.copy()
        if self.convention == "standard":
            parent = self.T_world_base if i == 0 else self._dh_distal(self.links[i - 1])
            return parent.copy()
        prev = self.T_world_base if i == 0 else np.eye(4)
        return prev @ _rot("x", lk.alpha) @ _trans(lk.a, 0, 0) @ _rot("z", lk.theta) @ _trans(0, 0, lk.d)

    def link_in_joint(self, i: int) -> np.ndarray:
        """Link frame i (where com and inertia are given) in joint i's frame, 4x4."""
        if self.convention == "whitney_lozinski":
            return self._wl_link(self.links[i])
        if self.convention == "frames":
            return np.eye(4)
        if self.convention == "standard":
            return self._dh_distal(self.links[i])
        return np.eye(4)

    def tool_pose(self, q: np.ndarray, T_flange_tool: np.ndarray | None = None) -> np.ndarray:
        """The tool frame in the world frame at joint positions ``q`` [rad | m], 4x4 (with the tool
        ``T_flange_tool`` in the last link frame instead of the description's, when given)."""
        T = np.eye(4)
        for i, lk in enumerate(self.links):
            T = T @ self.joint_placement(i)
            T = T @ (_rot("z", float(q[i])) if lk.joint == "revolute" else _trans(0.0, 0.0, float(q[i])))
        tool = self.T_flange_tool if T_flange_tool is None else T_flange_tool
        return T @ self.link_in_joint(self.dof - 1) @ tool

    def wrist_centre(self, tol: float = 1e-9) -> np.ndarray | None:
        """Where the last three joint axes meet, in the last joint's frame [m] (a spherical wrist: the point
        stays put in that frame whatever the joints), or None: fewer than 6 joints, a prismatic one among
        the last three, or axes that do not meet within ``tol`` [m]."""
        if self.dof < 6 or any(lk.joint != "revolute" for lk in self.links[-3:]):
            return None
        n = self.dof
        # The three joint frames at zero joint values, in the first one's frame: origin and z axis each.
        frames = [np.eye(4)]
        for k in (n - 2, n - 1):
            frames.append(frames[-1] @ self.joint_placement(k))
        A, b = np.zeros((3, 3)), np.zeros(3)
        for T in frames:
            P = np.eye(3) - np.outer(T[:3, 2], T[:3, 2])  # projects across the axis
            A += P
            b += P @ T[:3, 3]
        if np.linalg.matrix_rank(A, tol=1e-9) < 3:
            return None  # parallel axes
        x = np.linalg.solve(A, b)
        for T in frames:
            d = x - T[:3, 3]
            if np.linalg.norm(d - T[:3, 2] * float(T[:3, 2] @ d)) > tol:
                return None
        last = frames[-1]
        return np.asarray(last[:3, :3].T @ (x - last[:3, 3]))

    def tool_in_last_joint(self) -> np.ndarray:
        """Tool frame (T_ee applied to the last link frame) in the last joint's frame, 4x4."""
        return self.link_in_joint(self.dof - 1) @ self.T_flange_tool

    def tool_com_in_last_joint(self) -> np.ndarray:
        """The tool body's centre of mass in the last joint's frame [m]."""
        X = self.tool_in_last_joint()
        return X[:3, :3] @ np.asarray(self.tool_inertial.com) + X[:3, 3]

    def tool_inertia_in_last_joint(self) -> np.ndarray:
        """The tool body's inertia about its centre of mass with the last joint's axes [kg m²]."""
        R = self.tool_in_last_joint()[:3, :3]
        return R @ self.tool_inertial.body_inertia @ R.T

    def com_in_joint(self, i: int) -> np.ndarray:
        """Centre of mass of link i in joint i's frame [m]."""
        X = self.link_in_joint(i)
        return X[:3, :3] @ np.asarray(self.links[i].com) + X[:3, 3]

    def inertia_in_joint(self, i: int) -> np.ndarray:
        """Inertia of link i about its centre of mass with joint i's axes [kg m²]."""
        R = self.link_in_joint(i)[:3, :3]
        return R @ self.links[i].inertia_matrix @ R.T


def _limit(given: float | None, default: tuple[float, float], joint: str) -> float:
    return float(given) if given is not None else default[joint == "prismatic"]


def available_robots() -> list[str]:
    """Names of the robots shipped under ``robots/``."""
    if not ROBOTS_DIR.is_dir():
        return []
    return sorted(p.name for p in ROBOTS_DIR.iterdir() if (p / f"{p.name}.yaml").is_file())


def resolve_robot_path(name_or_path: str | Path) -> Path:
    """A shipped robot's YAML by name, or an existing file path; :class:`RobotNotFound` otherwise."""
    p = Path(name_or_path)
    if p.suffix in ROBOT_SUFFIXES or p.is_file():
        if not p.is_file():
            raise ConfigError("robot", f"no such robot description file: {p}")
        return p
    shipped = ROBOTS_DIR / str(name_or_path) / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    raise RobotNotFound(str(name_or_path), available_robots())
