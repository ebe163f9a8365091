"""URDF from a robot description, for tools that take URDF (and as a second route into Pinocchio).

Links are named ``base``, ``link1`` ... ``linkN``, ``tool``; URDF link frames are the description's joint
frames (z along the joint axis), so every link's inertial origin is its centre of mass in that frame.
"""

from __future__ import annotations

import math

import numpy as np

from nasrem.description.robot_description import RobotDescription


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix, as URDF uses."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-10:  # gimbal lock: put the whole rotation into yaw
        return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def _origin(T: np.ndarray) -> str:
    x, y, z = (repr(float(v)) for v in T[:3, 3])
    r, p, yw = (repr(v) for v in _rpy(T[:3, :3]))
    return f'<origin xyz="{x} {y} {z}" rpy="{r} {p} {yw}"/>'


def to_urdf(desc: RobotDescription) -> str:
    """The URDF text for ``desc`` (kinematic tree, inertias, limits, torque limits)."""
    lo, hi = desc.position_limits()
    tau = desc.torque_limits()
    damping = desc.viscous_friction()
    out = ['<?xml version="1.0"?>', f'<robot name="{desc.name}">', '  <link name="base"/>']
    parent = "base"
    for i, lk in enumerate(desc.links):
        name = f"link{i + 1}"
        out.append(f'  <link name="{name}">')
        if lk.mass > 0:
            c = desc.com_in_joint(i)
            I = desc.inertia_in_joint(i)
            out.append("    <inertial>")
            out.append(f'      <origin xyz="{float(c[0])!r} {float(c[1])!r} {float(c[2])!r}" rpy="0 0 0"/>')
            out.append(f'      <mass value="{float(lk.mass)!r}"/>')
            out.append(
                f'      <inertia ixx="{float(I[0, 0])!r}" ixy="{float(I[0, 1])!r}" ixz="{float(I[0, 2])!r}" '
                f'iyy="{float(I[1, 1])!r}" iyz="{float(I[1, 2])!r}" izz="{float(I[2, 2])!r}"/>'
            )
            out.append("    </inertial>")
        out.append("  </link>")
        jtype = "revolute" if lk.joint == "revolute" else "prismatic"
        effort = tau[i] if math.isfinite(tau[i]) else 1e6
        lower = lo[i] if math.isfinite(lo[i]) else -1e6
        upper = hi[i] if math.isfinite(hi[i]) else 1e6
        out.append(f'  <joint name="joint{i + 1}" type="{jtype}">')
        out.append(f'    <parent link="{parent}"/>')
        out.append(f'    <child link="{name}"/>')
        out.append(f"    {_origin(desc.joint_placement(i))}")
        out.append('    <axis xyz="0 0 1"/>')
        out.append(
            f'    <limit lower="{float(lower)!r}" upper="{float(upper)!r}" effort="{float(effort)!r}" velocity="10.0"/>'
        )
        out.append(f'    <dynamics damping="{float(damping[i])!r}"/>')
        out.append("  </joint>")
        parent = name
    out.append('  <link name="tool"/>')
    out.append('  <joint name="tool_joint" type="fixed">')
    out.append(f'    <parent link="{parent}"/>')
    out.append('    <child link="tool"/>')
    out.append(f"    {_origin(desc.tool_in_last_joint())}")
    out.append("  </joint>")
    out.append("</robot>")
    return "\n".join(out) + "\n"
