"""The robot's own meshes for the live view: what the simulated arm's MuJoCo model carries, per link.

A URDF or MJCF robot's plant is its file through MuJoCo's compiler (meshes MuJoCo reads: STL, OBJ),
so the view shows the same meshes the plant has: each mesh geom's vertices are expressed in the
frame of the chain link that carries it (the world model's ``link<i>`` frame: the view moves them
with the world model's forward kinematics of each logged sample), or in the world for the bodies
before the first joint. A YAML robot's plant has no meshes: the view draws its links as lines.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from nasrem.description.mjcf import load_plant
from nasrem.wm.robot import Robot


@dataclass(frozen=True)
class LinkMesh:
    """One mesh: ``link`` is the 0-based chain link that carries it (-1: fixed to the world), vertices
    [m] in that link's frame (or the world's), triangles as vertex indices."""

    link: int
    vertices: np.ndarray
    triangles: np.ndarray


def link_meshes(robot: Robot) -> list[LinkMesh]:
    """The meshes of ``robot``'s plant, per link (empty for a robot without mesh geoms)."""
    desc = robot.description
    if desc is None or desc.file is None:
        return []
    model = load_plant(desc)
    if model.nmesh == 0:
        return []
    data = mujoco.MjData(model)
    q = np.zeros(robot.dof)
    lo, hi = robot.lower, robot.upper
    q = np.clip(q, lo, hi)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    poses = robot.frame_poses(q)
    link_of_body = _link_of_body(model)
    out = []
    for g in range(model.ngeom):
        mesh = int(model.geom_dataid[g])
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or mesh < 0:
            continue
        v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        R, p = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
        world = model.mesh_vert[v0 : v0 + nv] @ R.T + p
        link = link_of_body[int(model.geom_bodyid[g])]
        if link >= 0:
            T = poses[f"link{link + 1}"]
            world = (world - T[:3, 3]) @ T[:3, :3]  # into the link's frame
        out.append(LinkMesh(link, world.astype(np.float32), model.mesh_face[f0 : f0 + nf].astype(np.uint32)))
    return out


def _link_of_body(model: mujoco.MjModel) -> list[int]:
    """For each body, the chain link (0-based, the joints' order) whose joint moves it; -1 before the first."""
    joint_of_body = {int(model.jnt_bodyid[j]): j for j in range(model.njnt)}
    out = []
    for b in range(model.nbody):
        k = b
        while k > 0 and k not in joint_of_body:
            k = int(model.body_parentid[k])
        out.append(joint_of_body.get(k, -1) if k > 0 else -1)
    return out
