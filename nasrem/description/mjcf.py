"""MJCF for MuJoCo from a robot description: the simulated arm that stands in for the hardware.

Built from the description only (never from the world model it is checked against), with the same
kinematic tree, inertias, armature (J_m G²), viscous damping (B G²), Coulomb friction and joint limits
as the world model, torque-limited motors, joint position / velocity / actuator-torque sensors, and a
six-axis force/torque sensor at the wrist (between the last link and the tool body).

Coulomb friction: MuJoCo's ``frictionloss`` is symmetric, so it carries the symmetric part
(T_c+ - T_c-)/2 · |G|; the asymmetric remainder (T_c+ + T_c-)/2 · |G|, a constant torque while the joint
moves, is applied by the simulated arm process (see :func:`coulomb_split`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from nasrem.description.environment import EnvironmentObject, add_environment
from nasrem.description.robot_description import RobotDescription

#: Names shared with the simulated arm (``nasrem.hw``) so it can find what it reads and drives.
TOOL_BODY = "tool"
WRIST_SITE = "wrist_ft"
WRIST_FORCE_SENSOR = "wrist_force"
WRIST_TORQUE_SENSOR = "wrist_torque"
EXACT_INERTIA_PREFIX = "nasrem_exact_inertia_"


@dataclass(frozen=True)
class MjcfOptions:
    """Simulation options: integrator step [s], integrator, link capsule radius [m]."""

    timestep_s: float = 0.001
    integrator: str = "implicitfast"
    capsule_radius_m: float = 0.04
    payload_mass_kg: float = 0.0
    payload_com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # in the tool frame
    #: Objects the tool tip can touch (:mod:`nasrem.description.environment`) and the tip's radius [m].
    environment: tuple[EnvironmentObject, ...] = ()
    tool_tip_radius_m: float = 0.01


def coulomb_split(desc: RobotDescription) -> tuple[np.ndarray, np.ndarray]:
    """(symmetric frictionloss, asymmetric bias) at the joints [N m]; see the module docstring."""
    pos, neg = desc.coulomb_friction()
    return (pos - neg) / 2.0, (pos + neg) / 2.0


def tool_body_inertial(desc: RobotDescription, opt: MjcfOptions) -> tuple[float, np.ndarray, np.ndarray]:
    """The body the wrist sensor carries: the tool's own (the description's ``tool`` mass) and the plant's
    payload together. (mass [kg], centre of mass [m] in the tool frame, 3x3 inertia [kg m²] about it;
    the payload is a near point mass, 1e-6 m kg m² on each axis, as the plant has always taken it)."""
    tool = desc.tool_inertial
    m_t, m_p = float(tool.mass), float(opt.payload_mass_kg)
    c_t, c_p = np.asarray(tool.com, dtype=float), np.asarray(opt.payload_com_m, dtype=float)
    mass = m_t + m_p
    if mass <= 0.0:
        return 0.0, c_p, np.zeros((3, 3))
    com = (m_t * c_t + m_p * c_p) / mass
    inertia = tool.body_inertia + np.eye(3) * 1e-6 * m_p
    for m, c in ((m_t, c_t), (m_p, c_p)):  # parallel axes to the common centre of mass
        r = c - com
        inertia = inertia + m * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return mass, com, inertia


def _fmt(values: np.ndarray | list[float] | tuple[float, ...]) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values).ravel())


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (largest-pivot method)."""
    t = np.trace(R)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    qa = np.array(q)
    return qa / np.linalg.norm(qa)


def _frame_attrs(T: np.ndarray) -> str:
    return f'pos="{_fmt(T[:3, 3])}" quat="{_fmt(_quat_wxyz(T[:3, :3]))}"'


def _full(I: np.ndarray) -> list[float]:
    return [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]  # MuJoCo order: xx yy zz xy xz yz


def physical_inertia(I: np.ndarray) -> tuple[np.ndarray, bool]:
    """The nearest inertia MuJoCo accepts (principal moments obey A + B >= C) and whether it changed.

    Published sets are not always physical (the PUMA 560 consensus link 3: 0.066 + 0.0125 < 0.086).
    The smaller two principal moments are raised by half the deficit each, keeping the axes."""
    w, V = np.linalg.eigh(I)
    deficit = w[2] - w[0] - w[1]
    if deficit <= 0:
        return I, False
    w = w + np.array([deficit / 2 + 1e-12, deficit / 2 + 1e-12, 0.0])
    return (V * w) @ V.T, True


def _inertial(mass: float, com: np.ndarray, I: np.ndarray) -> str:
    return f'<inertial pos="{_fmt(com)}" mass="{float(mass)!r}" fullinertia="{_fmt(_full(I))}"/>'


def to_mjcf(desc: RobotDescription, options: MjcfOptions | None = None) -> str:
    """The MJCF text of the simulated arm for ``desc`` (see the module docstring)."""
    opt = options or MjcfOptions()
    lo, hi = desc.position_limits()
    armature = desc.armature()
    damping = desc.viscous_friction()
    frictionloss, _ = coulomb_split(desc)
    limits = desc.torque_limits()
    r = opt.capsule_radius_m
    lines = [
        f"<mujoco model={quoteattr(desc.name)}>",
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{float(opt.timestep_s)!r}" integrator="{opt.integrator}"'
        f' gravity="{_fmt(desc.gravity)}"/>',
        "  <default>",
        f'    <geom type="capsule" size="{r!r}" contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>',
        "  </default>",
        "  <worldbody>",
        '    <light pos="0 0 3" dir="0 0 -1"/>',
        '    <geom name="floor" type="plane" size="2 2 0.05" rgba="0.3 0.3 0.35 1"/>',
    ]
    indent = "    "
    n = desc.dof
    exact_inertias: list[tuple[str, list[float]]] = []
    for i, lk in enumerate(desc.links):
        X = desc.joint_placement(i)
        lines.append(f'{indent}<body name="link{i + 1}" {_frame_attrs(X)}>')
        indent += "  "
        jtype = "hinge" if lk.joint == "revolute" else "slide"
        rng = f' range="{float(lo[i])!r} {float(hi[i])!r}"' if math.isfinite(lo[i]) else ""
        lines.append(
            f'{indent}<joint name="joint{i + 1}" type="{jtype}" axis="0 0 1"{rng}'
            f' armature="{float(armature[i])!r}" damping="{float(damping[i])!r}"'
            f' frictionloss="{float(frictionloss[i])!r}"/>'
        )
        if lk.mass > 0 or np.any(np.asarray(lk.inertia) != 0):
            I_exact = desc.inertia_in_joint(i)
            I_phys, changed = physical_inertia(I_exact)
            lines.append(indent + _inertial(lk.mass, desc.com_in_joint(i), I_phys))
            if changed:
                exact_inertias.append((f"link{i + 1}", _full(I_exact)))
        # Capsule from this joint's origin to the next joint's (or the tool's) origin.
        nxt = desc.joint_placement(i + 1) if i + 1 < n else desc.tool_in_last_joint()
        end = nxt[:3, 3]
        if np.linalg.norm(end) > 1e-6:
            lines.append(f'{indent}<geom name="link{i + 1}_geom" fromto="0 0 0 {_fmt(end)}"/>')
        else:
            lines.append(f'{indent}<geom name="link{i + 1}_geom" type="sphere" size="{r!r}"/>')
    # Tool body welded to the last link at the tool frame: the wrist F/T sensor measures what it carries.
    T_tool = desc.tool_in_last_joint()
    lines.append(f'{indent}<body name="{TOOL_BODY}" {_frame_attrs(T_tool)}>')
    m_tool, c_tool, I_tool = tool_body_inertial(desc, opt)
    if m_tool > 0.0:
        lines.append(f"{indent}  " + _inertial(m_tool, c_tool, I_tool))
    else:  # (MuJoCo refuses a zero fullinertia, not a zero diagonal)
        lines.append(f'{indent}  <inertial pos="{_fmt(c_tool)}" mass="0.0" diaginertia="0 0 0"/>')
    lines.append(f'{indent}  <site name="{WRIST_SITE}" size="0.01"/>')
    lines.append(f"{indent}</body>")
    for _ in range(n):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append("  </worldbody>")
    lines.append("  <actuator>")
    for i in range(n):
        ctrl = f' ctrlrange="{float(-limits[i])!r} {float(limits[i])!r}"' if math.isfinite(limits[i]) else ""
        lines.append(f'    <motor name="motor{i + 1}" joint="joint{i + 1}" gear="1"{ctrl}/>')
    lines.append("  </actuator>")
    lines.append("  <sensor>")
    for i in range(n):
        lines.append(f'    <jointpos name="q{i + 1}" joint="joint{i + 1}"/>')
    for i in range(n):
        lines.append(f'    <jointvel name="qd{i + 1}" joint="joint{i + 1}"/>')
    for i in range(n):
        lines.append(f'    <jointactuatorfrc name="tau{i + 1}" joint="joint{i + 1}"/>')
    lines.append(f'    <force name="{WRIST_FORCE_SENSOR}" site="{WRIST_SITE}"/>')
    lines.append(f'    <torque name="{WRIST_TORQUE_SENSOR}" site="{WRIST_SITE}"/>')
    lines.append("  </sensor>")
    if exact_inertias:
        # The description's own (non-physical) tensors: load_plant() puts them back after compiling.
        lines.append("  <custom>")
        for body, full in exact_inertias:
            lines.append(f'    <numeric name="{EXACT_INERTIA_PREFIX}{body}" data="{_fmt(full)}"/>')
        lines.append("  </custom>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def apply_exact_inertias(model: mujoco.MjModel) -> list[str]:
    """Put the description's exact inertia tensors (kept as custom numerics by :func:`to_mjcf`) back
    into a compiled model, so the plant carries the published numbers. Returns the bodies changed.

    MuJoCo checks physical consistency only when compiling; its dynamics need just a positive-definite
    tensor, which every description passes (checked when it is loaded)."""
    changed = []
    for k in range(model.nnumeric):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, k)
        if not name or not name.startswith(EXACT_INERTIA_PREFIX):
            continue
        body = name[len(EXACT_INERTIA_PREFIX) :]
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        adr = model.numeric_adr[k]
        xx, yy, zz, xy, xz, yz = model.numeric_data[adr : adr + 6]
        I_body = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        w, V = np.linalg.eigh(I_body)
        if np.linalg.det(V) < 0:
            V[:, 0] = -V[:, 0]
        model.body_inertia[bid] = w
        model.body_iquat[bid] = _quat_wxyz(V)
        changed.append(body)
    return changed


def load_plant(desc: RobotDescription, options: MjcfOptions | None = None) -> mujoco.MjModel:
    """The compiled MuJoCo model of the simulated arm, carrying the description's exact inertias (a
    URDF or MJCF robot: its own file through MuJoCo's compiler, :mod:`nasrem.description.mjcf_file`)."""
    if desc.file is not None:
        from nasrem.description.mjcf_file import plant_from_file

        return plant_from_file(desc, options)
    opt = options or MjcfOptions()
    if opt.environment:
        spec = mujoco.MjSpec.from_string(to_mjcf(desc, opt))
        add_environment(spec, spec.body(TOOL_BODY), opt.environment, opt.tool_tip_radius_m)
        model = spec.compile()
    else:
        model = mujoco.MjModel.from_xml_string(to_mjcf(desc, opt))
    apply_exact_inertias(model)
    return model
