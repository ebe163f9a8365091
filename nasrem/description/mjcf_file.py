"""The simulated arm of a URDF or MJCF robot: the user's file through MuJoCo's own compiler.

MuJoCo reads the file (``mujoco.MjSpec``), independently of Pinocchio's reading of it that the world
model comes from (:mod:`nasrem.description.robot_file`), and the plant is made from that reading:

- meshes: ``package://`` and relative paths are resolved against the file's folder and its parents,
  then the folders of ``NASREM_PACKAGE_PATH`` and ``ROS_PACKAGE_PATH`` (``:``-separated); a mesh MuJoCo
  cannot decode (Collada ``.dae``) is left out with its geom (:data:`MESH_SUFFIXES`), and a URDF's
  visual geoms are discarded (``discardvisual``). The dynamics never depend on meshes: inertias come
  from the file's ``<inertial>``/``<inertial>`` elements (``inertiafromgeom`` false).
- joints off the chain are locked at the description's ``locked`` positions: the joint is removed and
  its child body placed where that position puts it (with the equalities and tendons naming it);
- the file's actuators (an MJCF's position or velocity servos) are replaced by one torque motor per
  chain joint, in chain order, limited to the description's torque limits: the servo level commands
  torques;
- armature, damping and dry friction of the chain joints are MuJoCo's reading of the file, or the
  overlay's where it gives a joint's motor;
- the tool body with the wrist force/torque site sits at the description's tool transform on the tip
  link, and collisions are off (the arm touches nothing; contact is the force control issue's).
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import mujoco
import numpy as np

from nasrem.description.environment import add_environment
from nasrem.description.mjcf import (
    TOOL_BODY,
    WRIST_FORCE_SENSOR,
    WRIST_SITE,
    WRIST_TORQUE_SENSOR,
    MjcfOptions,
    _quat_wxyz,
    coulomb_split,
    tool_body_inertial,
)
from nasrem.description.robot_description import RobotDescription
from nasrem.errors import ConfigError

#: Mesh files MuJoCo decodes.
MESH_SUFFIXES = (".stl", ".obj", ".msh")
PACKAGE_PATH_VARS = ("NASREM_PACKAGE_PATH", "ROS_PACKAGE_PATH")


def package_roots(path: Path) -> list[Path]:
    """Where ``package://NAME/...`` is looked for: the file's folder and each parent (a package is a
    folder there named NAME), then the folders of NASREM_PACKAGE_PATH and ROS_PACKAGE_PATH."""
    roots = [path.parent, *path.parent.parents]
    for var in PACKAGE_PATH_VARS:
        roots += [Path(p) for p in os.environ.get(var, "").split(":") if p]
    return roots


def _resolve(uri: str, folder: Path, roots: list[Path]) -> Path | None:
    if uri.startswith("package://"):
        rel = uri[len("package://") :]
        return next((r / rel for r in roots if (r / rel).is_file()), None)
    p = Path(uri)
    p = p if p.is_absolute() else folder / p
    return p if p.is_file() else None


def unreadable_meshes(path: Path, kind: str) -> list[tuple[str, str]]:
    """The meshes of a robot file the plant leaves out, with why (for the run's notes). A URDF's visual
    meshes are discarded anyway and not listed."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    if kind == "urdf":
        files = [m.get("filename", "") for c in root.iter("collision") for m in c.iter("mesh")]
    else:
        files = [m.get("file", "") for m in root.iter("mesh") if m.get("file")]
    roots = package_roots(path)
    out = []
    for f in files:
        found = _resolve(f, path.parent, roots)
        if found is None:
            out.append((f, "not found"))
        elif found.suffix.lower() not in MESH_SUFFIXES:
            out.append((f, "MuJoCo cannot read it"))
    return out


def _spec(desc: RobotDescription) -> mujoco.MjSpec:
    assert desc.file is not None
    path = Path(desc.file)
    text = path.read_text()
    if desc.file_kind == "urdf":  # MuJoCo's URDF extension: keep every link body, drop visuals
        text = re.sub(
            r"(<robot\b[^>]*>)",
            r'\1<mujoco><compiler discardvisual="true" fusestatic="false" inertiafromgeom="false"/></mujoco>',
            text,
            count=1,
        )
    try:
        spec = mujoco.MjSpec.from_string(text) if desc.file_kind == "urdf" else mujoco.MjSpec.from_file(str(path))
    except (ValueError, RuntimeError) as exc:
        raise ConfigError("robot", f"MuJoCo cannot read {path}: {exc}") from None
    spec.modelfiledir = str(path.parent)
    if desc.file_kind == "urdf":
        # A URDF's visual geoms (MuJoCo's URDF reader makes them contype = conaffinity = 0) go now, and
        # discardvisual is turned off: the plant sets every geom collision-free, which it would discard.
        for g in list(spec.geoms):
            if g.contype == 0 and g.conaffinity == 0:
                spec.delete(g)
        spec.compiler.discardvisual = False
    roots = package_roots(path)
    meshdir = Path(spec.meshdir) if spec.meshdir else Path()
    dropped = set()
    for m in spec.meshes:
        found = _resolve(m.file, path.parent / meshdir, roots)
        if found is None or found.suffix.lower() not in MESH_SUFFIXES:
            dropped.add(m.name)  # (the description's notes say so: unreadable_meshes)
        else:
            m.file = str(found.resolve())
    for g in list(spec.geoms):
        if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname in dropped:
            spec.delete(g)
    for m in list(spec.meshes):
        if m.name in dropped:
            spec.delete(m)
    return spec


def _lock(spec: mujoco.MjSpec, joint: mujoco.MjsJoint, q: float) -> None:
    """Remove ``joint``, its child body placed where position ``q`` puts it."""
    body = joint.parent
    if body.alt.type != mujoco.mjtOrientation.mjORIENTATION_QUAT:
        body.quat = spec.resolve_orientation(
            degree=spec.compiler.degree, sequence=spec.compiler.eulerseq, orientation=body.alt
        )
        body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
    axis = np.asarray(joint.axis, dtype=float)
    axis /= np.linalg.norm(axis)
    R0_flat = np.zeros(9)
    mujoco.mju_quat2Mat(R0_flat, np.asarray(body.quat, dtype=float))
    R0 = R0_flat.reshape(3, 3)
    if joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
        body.pos = np.asarray(body.pos) + R0 @ (axis * q)
    elif joint.type == mujoco.mjtJoint.mjJNT_HINGE:
        turn = np.zeros(4)
        mujoco.mju_axisAngle2Quat(turn, axis, q)
        Rj = np.zeros(9)
        mujoco.mju_quat2Mat(Rj, turn)
        p = np.asarray(joint.pos, dtype=float)
        body.pos = np.asarray(body.pos) + R0 @ (p - Rj.reshape(3, 3) @ p)
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, np.asarray(body.quat, dtype=float), turn)
        body.quat = quat
    name = joint.name
    spec.delete(joint)
    for e in list(spec.equalities):
        if name in (e.name1, e.name2):
            spec.delete(e)
    for t in list(spec.tendons):
        if any(getattr(w, "target", None) == name for w in getattr(t, "path", [])):
            spec.delete(t)


def plant_from_file(desc: RobotDescription, options: MjcfOptions | None = None) -> mujoco.MjModel:
    """The compiled MuJoCo model of a URDF or MJCF robot's simulated arm (module docstring)."""
    spec = plant_spec(desc, options)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise ConfigError("robot", f"MuJoCo refuses the plant of {desc.file}: {exc}") from None
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, k) for k in range(model.njnt)]
    chain = desc.joint_names()
    if names != chain or model.nq != len(chain):
        raise ConfigError("robot", f"MuJoCo orders the joints of {desc.file} {names}, the world model {chain}")
    return model


def plant_spec(desc: RobotDescription, options: MjcfOptions | None = None) -> mujoco.MjSpec:
    """The MuJoCo spec of a URDF or MJCF robot's simulated arm, before compiling."""
    opt = options or MjcfOptions()
    spec = _spec(desc)
    chain = desc.joint_names()
    locked = dict(desc.locked)
    for j in list(spec.joints):
        if j.name in chain:
            continue
        if j.type == mujoco.mjtJoint.mjJNT_FREE:
            raise ConfigError("robot", f"{desc.file}: a floating base (free joint {j.name!r}); the arm must be fixed")
        _lock(spec, j, locked.get(j.name, 0.0))
    for a in list(spec.actuators):
        spec.delete(a)
    for e in list(spec.equalities):  # closed loops were refused when the description was read
        spec.delete(e)
    for s in list(spec.sensors):
        spec.delete(s)
    armature = desc.armature()
    damping = desc.viscous_friction()
    frictionloss, _ = coulomb_split(desc)
    limits = desc.torque_limits()
    by_name = {j.name: j for j in spec.joints}
    missing = [n for n in chain if n not in by_name]
    if missing:
        raise ConfigError("robot", f"MuJoCo's reading of {desc.file} has no joint {', '.join(missing)}")
    for i, name in enumerate(chain):
        j = by_name[name]
        if name in desc.motors_given:  # the overlay's motor; else MuJoCo's own reading of the file
            j.armature = float(armature[i])
            d = np.zeros(np.size(j.damping))  # MuJoCo 4: [linear, ...] coefficients
            d[0] = float(damping[i])
            j.damping = d if d.size > 1 else float(d[0])
            j.frictionloss = float(frictionloss[i])
        a = spec.add_actuator(name=f"motor{i + 1}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_motor()
        if math.isfinite(limits[i]):
            a.ctrlrange = [-float(limits[i]), float(limits[i])]
            a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
    for g in spec.geoms:  # the arm touches nothing (contact is the force control issue's)
        g.contype = 0
        g.conaffinity = 0
    tip = spec.body(desc.tip_link) if desc.tip_link else None
    if tip is None:
        raise ConfigError("robot", f"MuJoCo's reading of {desc.file} has no body {desc.tip_link!r}")
    T = desc.tool_in_tip
    # (named apart from the file's links: a URDF may well have a link called "tool")
    tool = tip.add_body(name=f"nasrem_{TOOL_BODY}", pos=T[:3, 3], quat=_quat_wxyz(T[:3, :3]))
    m_tool, c_tool, I_tool = tool_body_inertial(desc, opt)
    tool.mass = m_tool
    tool.ipos = c_tool
    if m_tool > 0.0:
        tool.fullinertia = [I_tool[0, 0], I_tool[1, 1], I_tool[2, 2], I_tool[0, 1], I_tool[0, 2], I_tool[1, 2]]
    else:  # (MuJoCo refuses a zero fullinertia, not a zero diagonal)
        tool.inertia = np.zeros(3)
    tool.explicitinertial = True
    tool.add_site(name=WRIST_SITE, size=[0.01, 0.01, 0.01])
    add_environment(spec, tool, opt.environment, opt.tool_tip_radius_m)
    spec.add_sensor(
        name=WRIST_FORCE_SENSOR,
        type=mujoco.mjtSensor.mjSENS_FORCE,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=WRIST_SITE,
    )
    spec.add_sensor(
        name=WRIST_TORQUE_SENSOR,
        type=mujoco.mjtSensor.mjSENS_TORQUE,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=WRIST_SITE,
    )
    spec.option.timestep = float(opt.timestep_s)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = np.asarray(desc.gravity, dtype=float)
    return spec
