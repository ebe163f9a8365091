"""A user's arm from its own URDF or MJCF file: the serial chain, read by Pinocchio, as a description.

``robot:`` in a run configuration may name a URDF (``.urdf``) or MJCF (``.xml``, ``.mjcf``) file, or a
mapping that says which chain of it is the arm and adds what the file lacks (also the content of a
robot YAML with a ``file:`` key, the *overlay*)::

    robot:
      file: ur5_robot.urdf            # relative to the YAML (or the working directory)
      base_link: base_link            # optional: the chain's first link (default: the file's root)
      tip_link: tool0                 # optional: the chain's last link (see below)
      tool: {xyz: [0, 0, 0.1], rpy: [0, 0, 0]}   # optional: the tool frame in the tip link's frame
      locked: {finger_joint1: 0.02}   # optional: positions of the joints off the chain [rad | m]
      joints:                         # optional, per joint name: what a URDF does not carry
        shoulder_pan_joint: {motor: {inertia: 2e-5, gear_ratio: 100, viscous: 0.0, coulomb: [0, 0],
                                     torque_limit: 150}, velocity_limit: 3.14, acceleration_limit: 10}
      sensors: {...}                  # as in a YAML robot description

The file is parsed by Pinocchio (``buildModelFromUrdf`` / ``buildModelFromMJCF``); the simulated arm
compiles the same file with MuJoCo's own compiler (:mod:`nasrem.description.mjcf_file`), so one file
feeds both and the self-test (:mod:`nasrem.run.robot_check`) compares two independent readings of it.

The chain: with ``tip_link``, the joints from ``base_link`` (default: the root) to it. Without it, a
file whose movable joints form one chain (fixed frames such as ``tool0`` hanging off it do not count)
uses the last moving link, and :attr:`RobotDescription.notes` says so; a file whose movable joints
branch (a gripper's fingers) is refused with the candidate tip links listed. Joints off the chain
(fingers, mimic joints) are locked at ``locked`` (default: 0, or the nearest limit), in the model
(Pinocchio's ``buildReducedModel``, their links' inertia lumped into the chain) and in the plant.

The chain becomes a description in the ``frames`` convention: each joint's frame in the previous
one's with its z axis turned onto the joint axis, each link's inertia in its joint's frame. URDF
``continuous`` joints are revolute joints without position limits. What the file lacks comes from
``joints:`` (a joint's ``motor`` there replaces the file's armature, damping and dry friction, in the
model and the plant alike); where neither has it, documented defaults (:data:`DEFAULTS`), listed in
``notes``:
the gear ratio 1 (the encoders on the joint), no rotor inertia or friction beyond the file's own
``<dynamics>``, the torque limit the file's effort or 100 N m, the velocity limit the file's or
:data:`DEFAULTS`, the acceleration limit :data:`DEFAULTS`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from nasrem.description.description_reader import DescriptionReader
from nasrem.description.robot_description import Link, Motor, RobotDescription
from nasrem.errors import ConfigError

#: Suffixes of the robot files Pinocchio and MuJoCo read.
URDF_SUFFIXES = (".urdf",)
MJCF_SUFFIXES = (".xml", ".mjcf")
#: Values used where neither the file nor the overlay gives one (revolute, prismatic).
DEFAULTS = {
    "torque_limit": (100.0, 500.0),  # [N m], [N]
    "velocity_limit": (2.0, 0.5),  # [rad/s], [m/s]
    "acceleration_limit": (10.0, 2.0),  # [rad/s²], [m/s²]
}
#: Pinocchio joint models by kind: a revolute or prismatic axis is read from the joint.
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
_CONTINUOUS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


@dataclass(frozen=True)
class RobotFileSpec:
    """Which file, and which chain of it, is the arm (see the module docstring)."""

    file: Path
    base_link: str | None = None
    tip_link: str | None = None
    tool: np.ndarray | None = None  # 4x4 in the tip link's frame
    locked: tuple[tuple[str, float], ...] = ()
    joints: tuple[tuple[str, dict[str, Any]], ...] = ()  # per joint name: motor, velocity/acceleration limits
    sensors: Any = None
    name: str | None = None

    @property
    def kind(self) -> str:
        return "urdf" if self.file.suffix.lower() in URDF_SUFFIXES else "mjcf"


def is_robot_file(path: Path) -> bool:
    """Whether ``path`` names a URDF or MJCF file (by its suffix)."""
    return path.suffix.lower() in URDF_SUFFIXES + MJCF_SUFFIXES


def spec_from_mapping(data: dict[str, Any], folder: Path, source: str, key: str = "robot") -> RobotFileSpec:
    """A :class:`RobotFileSpec` from a ``robot:`` mapping or an overlay YAML (paths relative to ``folder``)."""
    v = DescriptionReader(source)
    allowed = {"name", "file", "base_link", "tip_link", "tool", "locked", "joints", "sensors"}
    v.allowed_keys(key, data, allowed)
    if "file" not in data:
        raise ConfigError(f"{key}.file", "missing (required): the URDF or MJCF file of the arm", source)
    file = Path(v.string(f"{key}.file", data["file"]))
    if not file.is_absolute():
        file = folder / file
    if not is_robot_file(file):
        raise ConfigError(f"{key}.file", f"{file}: expected a .urdf, .xml or .mjcf file", source)
    if not file.is_file():
        raise ConfigError(f"{key}.file", f"no such file: {file}", source)
    locked = data.get("locked") or {}
    if not isinstance(locked, dict):
        raise ConfigError(f"{key}.locked", "expected a mapping of joint name to position", source)
    joints = data.get("joints") or {}
    if not isinstance(joints, dict):
        raise ConfigError(f"{key}.joints", "expected a mapping of joint name to its motor and limits", source)
    for name, j in joints.items():
        if not isinstance(j, dict):
            raise ConfigError(f"{key}.joints.{name}", "expected a mapping", source)
        v.allowed_keys(f"{key}.joints.{name}", j, {"motor", "velocity_limit", "acceleration_limit"})
    return RobotFileSpec(
        file=file,
        base_link=v.string(f"{key}.base_link", data["base_link"]) if data.get("base_link") else None,
        tip_link=v.string(f"{key}.tip_link", data["tip_link"]) if data.get("tip_link") else None,
        tool=v.pose(f"{key}.tool", data.get("tool")) if data.get("tool") is not None else None,
        locked=tuple((str(n), v.number(f"{key}.locked.{n}", x)) for n, x in locked.items()),
        joints=tuple((str(n), j) for n, j in joints.items()),
        sensors=data.get("sensors"),
        name=v.string(f"{key}.name", data["name"]) if data.get("name") else None,
    )


def _parse(spec: RobotFileSpec, key: str) -> pin.Model:
    """The file through Pinocchio, with a message naming the file for what it cannot read."""
    path = spec.file
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(key, f"{path} is not a readable XML file: {exc}") from None
    expected = "robot" if spec.kind == "urdf" else "mujoco"
    if root.tag != expected:
        raise ConfigError(key, f"{path}: a {spec.kind.upper()} file has a <{expected}> root, this one <{root.tag}>")
    if spec.kind == "mjcf":
        _refuse_mjcf_features(root, path, key)
    try:
        if spec.kind == "urdf":
            return pin.buildModelFromUrdf(str(path))
        return pin.buildModelFromMJCF(str(path))
    except (RuntimeError, ValueError, IndexError) as exc:
        raise ConfigError(key, f"cannot read {path}: {exc}") from None


def _refuse_mjcf_features(root: ET.Element, path: Path, key: str) -> None:
    """What the servo level's world model does not cover, in an MJCF: a floating base, closed loops."""
    free = root.find(".//freejoint")
    if free is None:
        free = next((j for j in root.iter("joint") if j.get("type") == "free"), None)
    if free is not None:
        raise ConfigError(key, f"{path}: a floating base (free joint {free.get('name', '')!r}); the arm must be fixed")
    for eq in ("connect", "weld"):
        loop = root.find(f".//equality/{eq}")
        if loop is not None:
            raise ConfigError(key, f"{path}: a closed kinematic loop (equality {eq}); only serial chains are covered")


def _joint_kind(jm: Any, name: str, key: str) -> tuple[str, bool, np.ndarray]:
    """(revolute | prismatic, continuous, axis) of a Pinocchio joint model."""
    short = jm.shortname()
    if short in _REVOLUTE + _CONTINUOUS + _PRISMATIC:
        e = jm.extract()
        axis = np.asarray(e.axis if hasattr(e, "axis") else e.getMotionAxis(), dtype=float).ravel()[:3]
        if short in _PRISMATIC:
            return "prismatic", False, axis / np.linalg.norm(axis)
        return "revolute", short in _CONTINUOUS, axis / np.linalg.norm(axis)
    what = {"JointModelFreeFlyer": "a floating base", "JointModelSpherical": "a ball joint"}.get(short, short)
    raise ConfigError(key, f"joint {name!r} is {what}; the note's world model covers revolute and prismatic joints")


def _z_onto(axis: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``axis`` (the smallest turn from z)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, axis))
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])  # half a turn about x
    k = np.cross(z, axis)
    s = float(np.linalg.norm(k))
    k /= s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _body_frame(model: pin.Model, link: str, key: str) -> int:
    if not model.existBodyName(link):
        bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        raise ConfigError(key, f"no link {link!r} in the file; its links: {', '.join(bodies)}")
    return model.getBodyId(link)


def _chain(model: pin.Model, spec: RobotFileSpec, key: str, notes: list[str]) -> tuple[list[int], int]:
    """The chain's joint ids (root first) and the tip link's frame id."""
    movable = list(range(1, model.njoints))
    if spec.tip_link is not None:
        tip = _body_frame(model, spec.tip_link, f"{key}.tip_link")
    else:
        children = {j: [c for c in movable if model.parents[c] == j] for j in movable}
        leaves = [j for j in movable if not children[j]]
        if len(leaves) != 1:
            tips = [f.name for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint in leaves]
            raise ConfigError(
                f"{key}.tip_link",
                f"the movable joints of {spec.file.name} branch; name the arm's tip link, one of: {', '.join(tips)}",
            )
        tip = next(i for i, f in enumerate(model.frames) if f.type == pin.FrameType.BODY and f.parentJoint == leaves[0])
        notes.append(f"tip link {model.frames[tip].name} (the last moving link; robot.tip_link chooses another)")
    last = model.frames[tip].parentJoint
    chain = [j for j in model.supports[last].tolist() if j > 0]
    if spec.base_link is not None:
        base = _body_frame(model, spec.base_link, f"{key}.base_link")
        above = set(model.supports[model.frames[base].parentJoint].tolist())
        if model.frames[base].parentJoint not in chain and model.frames[base].parentJoint != 0:
            raise ConfigError(f"{key}.base_link", f"{spec.base_link!r} is not on the way to the tip link")
        chain = [j for j in chain if j not in above]
    if not chain:
        raise ConfigError(f"{key}.tip_link", "no movable joint between the base and the tip link")
    return chain, tip


def _urdf_mimics(path: Path) -> dict[str, tuple[str, float, float]]:
    """A URDF's mimic joints: name -> (the joint it follows, multiplier, offset)."""
    out = {}
    for joint in ET.parse(path).getroot().iter("joint"):
        m = joint.find("mimic")
        if m is not None and joint.get("name") and m.get("joint"):
            out[joint.get("name", "")] = (
                m.get("joint", ""),
                float(m.get("multiplier", 1.0)),
                float(m.get("offset", 0.0)),
            )
    return out


def _lock_positions(model: pin.Model, lock: list[int], spec: RobotFileSpec, key: str) -> np.ndarray:
    """The locked joints' positions: as given, else a URDF mimic joint's from the joint it follows,
    else 0 (or the nearest limit)."""
    q = pin.neutral(model)
    given = dict(spec.locked)
    mimics = _urdf_mimics(spec.file) if spec.kind == "urdf" else {}
    chosen: dict[str, float] = {}
    for j in sorted(lock, key=lambda j: model.names[j] in mimics):  # the followed joints first
        jm, name = model.joints[j], model.names[j]
        if jm.nq != 1:
            continue  # a locked continuous joint stays at its neutral (cos 1, sin 0)
        lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
        if name in given:
            x = given.pop(name)
        elif name in mimics and mimics[name][0] in chosen:
            master, k, offset = mimics[name]
            x = k * chosen[master] + offset
        else:
            x = min(max(0.0, lo), hi)
        chosen[name] = q[jm.idx_q] = x
    if given:
        raise ConfigError(f"{key}.locked", f"not joints off the chain: {', '.join(given)}")
    return q


def _mujoco_reading(path: Path) -> Any:
    """MuJoCo's compile of an MJCF file, for the two facts Pinocchio's MJCF parser does not carry."""
    import mujoco

    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ConfigError("robot", f"MuJoCo cannot read {path}: {exc}") from None


def _mjcf_actuator_limits(m: Any) -> dict[str, float]:
    """An MJCF's torque limit per joint: its actuators' forcerange, else the joint's actuatorfrcrange
    (MuJoCo's reading ``m``; Pinocchio's MJCF parser leaves the effort unlimited)."""
    import mujoco

    out: dict[str, float] = {}
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or not m.actuator_forcelimited[a]:
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[a, 0]))
        out[name] = float(np.max(np.abs(m.actuator_forcerange[a])))
    for j in range(m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        if name not in out and m.jnt_actfrclimited[j]:
            out[name] = float(np.max(np.abs(m.jnt_actfrcrange[j])))
    return out


def _mjcf_base_pose(m: Any, full: pin.Model, first: int) -> np.ndarray:
    """Where the chain's base sits in the world of an MJCF file.

    Pinocchio 4.1's MJCF parser drops the pose of a root body that has no joint (a ``base`` body at
    ``pos="0 0 0.1"``, a menagerie arm's ``quat``): the first joint comes out placed relative to the
    world as if that body were at the origin. The missing transform is taken from MuJoCo's reading of
    the file (``m``) at its reference configuration: the first chain joint's body pose there, less the
    placement Pinocchio gives it (identity when both agree). Only the base pose comes from MuJoCo;
    the chain itself is Pinocchio's, and the self-test compares the two readings' tool poses."""
    import mujoco

    if full.parents[first] != 0:
        return np.eye(4)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, full.names[first])
    if jid < 0:
        return np.eye(4)
    body = m.jnt_bodyid[jid]
    T_body = np.eye(4)
    T_body[:3, :3] = d.xmat[body].reshape(3, 3)
    T_body[:3, 3] = d.xpos[body]
    T_joint = T_body.copy()
    T_joint[:3, 3] = T_body[:3, 3] + T_body[:3, :3] @ m.jnt_pos[jid]
    return T_joint @ np.linalg.inv(full.jointPlacements[first].homogeneous)


def load_file_description(spec: RobotFileSpec, source: str, key: str = "robot") -> RobotDescription:
    """The chain of ``spec.file`` as a ``frames`` description (module docstring)."""
    full = _parse(spec, key)
    notes: list[str] = []
    chain, tip = _chain(full, spec, key, notes)
    lock = [j for j in range(1, full.njoints) if j not in chain]
    names = [full.names[j] for j in chain]
    q_lock = _lock_positions(full, lock, spec, key)
    model = pin.buildReducedModel(full, lock, q_lock) if lock else full
    overlay = dict(spec.joints)
    unknown = [n for n in overlay if n not in names]
    if unknown:
        raise ConfigError(
            f"{key}.joints", f"not joints of the chain: {', '.join(unknown)}; the chain: {', '.join(names)}"
        )
    v = DescriptionReader(source)
    links: list[Link] = []
    R_prev = np.eye(3)
    defaulted: dict[str, list[str]] = {}  # "what value" -> the joints that got it by default
    mj = _mujoco_reading(spec.file) if spec.kind == "mjcf" else None
    mjcf_effort = _mjcf_actuator_limits(mj) if mj is not None else {}
    for name in names:
        j = model.getJointId(name)
        jm = model.joints[j]
        kind, continuous, axis = _joint_kind(jm, name, key)
        R = _z_onto(axis)
        P = model.jointPlacements[j].homogeneous.copy()
        P[:3, :3] = R_prev.T @ P[:3, :3] @ R
        P[:3, 3] = R_prev.T @ P[:3, 3]
        inertia = model.inertias[j]
        com = R.T @ np.asarray(inertia.lever)
        I = R.T @ np.asarray(inertia.inertia) @ R
        iq, iv = jm.idx_q, jm.idx_v
        limits = None if continuous else (float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq]))
        if limits is not None and not (math.isfinite(limits[0]) and abs(limits[0]) < 1e9 and limits[0] < limits[1]):
            limits = None
        prismatic = kind == "prismatic"
        extra = overlay.get(name, {})
        motor = v.motor(f"{key}.joints.{name}.motor", extra.get("motor")) if extra.get("motor") else None
        effort = float(model.effortLimit[iv])
        if not 0 < effort < 1e9:
            effort = mjcf_effort.get(name, math.inf)  # an MJCF's actuator forcerange (Pinocchio does not read it)
        if motor is None:  # the file's effort, damping and dry friction, on the joint (gear ratio 1)
            torque = effort if 0 < effort < 1e9 else DEFAULTS["torque_limit"][prismatic]
            if not 0 < effort < 1e9:
                defaulted.setdefault(f"torque limit {torque:g}", []).append(name)
            fr = float(model.friction[iv])
            motor = Motor(
                inertia=float(model.armature[iv]),
                viscous=float(model.damping[iv]),
                coulomb=(fr, -fr),
                torque_limit=torque,
            )
        velocity = extra.get("velocity_limit")
        if velocity is None:
            file_v = float(model.velocityLimit[iv])
            velocity = file_v if 0 < file_v < 1e9 else DEFAULTS["velocity_limit"][prismatic]
            if not 0 < file_v < 1e9:
                defaulted.setdefault(f"velocity limit {velocity:g}", []).append(name)
        accel = extra.get("acceleration_limit")
        if accel is None:
            accel = DEFAULTS["acceleration_limit"][prismatic]
            defaulted.setdefault(f"acceleration limit {accel:g}", []).append(name)
        links.append(
            Link(
                joint=kind,
                a=0.0,
                alpha=0.0,
                d=0.0,
                theta=0.0,
                limits=limits,
                mass=float(inertia.mass),
                com=(float(com[0]), float(com[1]), float(com[2])),
                inertia=(I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[1, 2], I[0, 2]),
                motor=motor,
                placement=P,
                name=name,
                velocity_limit=v.number(f"{key}.joints.{name}.velocity_limit", velocity),
                acceleration_limit=v.number(f"{key}.joints.{name}.acceleration_limit", accel),
            )
        )
        R_prev = R
    notes += [f"{what} (default) for {', '.join(joints)}" for what, joints in defaulted.items()]
    # The tool: the tip link's frame in the last joint's (turned) frame, then the given tool transform.
    T_tip = model.frames[model.getFrameId(full.frames[tip].name)].placement.homogeneous.copy()
    T_tip[:3, :3] = R_prev.T @ T_tip[:3, :3]
    T_tip[:3, 3] = R_prev.T @ T_tip[:3, 3]
    T_tool = T_tip @ (spec.tool if spec.tool is not None else np.eye(4))
    g = np.asarray(model.gravity.linear, dtype=float)
    T_world_base = _mjcf_base_pose(mj, full, chain[0]) if mj is not None else np.eye(4)
    from nasrem.description.mjcf_file import unreadable_meshes

    notes += [f"mesh {m} left out of the plant ({why})" for m, why in unreadable_meshes(spec.file, spec.kind)]
    return RobotDescription(
        name=spec.name or full.name or spec.file.stem,
        convention="frames",
        links=tuple(links),
        gravity=(float(g[0]), float(g[1]), float(g[2])),
        T_world_base=T_world_base,
        T_flange_tool=T_tool,
        sensors=v.sensors(f"{key}.sensors", spec.sensors, len(links)),
        source=source,
        file=str(spec.file),
        file_kind=spec.kind,
        tip_link=full.frames[tip].name,
        tool_in_tip=spec.tool if spec.tool is not None else np.eye(4),
        motors_given=tuple(n for n in names if overlay.get(n, {}).get("motor")),
        locked=tuple((full.names[j], float(q_lock[full.joints[j].idx_q])) for j in lock if full.joints[j].nq == 1),
        notes=tuple(notes),
    )
