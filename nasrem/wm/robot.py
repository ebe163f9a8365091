"""The world model's robot: a Pinocchio model built from a robot description (or a URDF).

:class:`Robot` is the kinematic and dynamic model World Modeling maintains (NIST TN 1258 §1, §4.1, §4.2).
Its methods are the public API users and checks rely on; they return fresh arrays and are meant for
analysis and tests. The servo-rate support processes use the preallocated classes of
:mod:`nasrem.wm.kinematics` and :mod:`nasrem.wm.dynamics` on the same Pinocchio model instead.

Frames: ``world`` is Pinocchio's universe frame; the base sits at T_w in it and the tool frame is
T_ee in the last link frame (the "flange"), both from the description. Twists and Jacobian rows are
ordered [v; ω] (linear first), wrenches [f; m].
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from nasrem.description.mjcf import MjcfOptions, to_mjcf
from nasrem.description.robot_description import RobotDescription
from nasrem.description.urdf import to_urdf
from nasrem.errors import ConfigError, NasremError
from nasrem.wm.dynamics import matrix

FLANGE_FRAME = "flange"
TOOL_FRAME = "tool"
JACOBIAN_FRAMES = {
    "world": pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,  # tool-point velocity, world axes
    "end_effector": pin.ReferenceFrame.LOCAL,  # tool-point velocity, tool axes
}


def _se3(T: np.ndarray) -> pin.SE3:
    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def build_pinocchio_model(desc: RobotDescription) -> pin.Model:
    """The Pinocchio model of ``desc``: joints along z of the description's joint frames, link
    inertias moved into those frames, rotor inertia as ``armature``, flange and tool frames."""
    model = pin.Model()
    model.name = desc.name
    lo, hi = desc.position_limits()
    effort = desc.torque_limits()
    parent = 0
    for i, lk in enumerate(desc.links):
        jmodel = pin.JointModelRZ() if lk.joint == "revolute" else pin.JointModelPZ()
        jid = model.addJoint(
            parent,
            jmodel,
            _se3(desc.joint_placement(i)),
            f"joint{i + 1}",
            np.array([effort[i] if np.isfinite(effort[i]) else 1e9]),
            np.array([1e9]),
            np.array([lo[i] if np.isfinite(lo[i]) else -1e9]),
            np.array([hi[i] if np.isfinite(hi[i]) else 1e9]),
        )
        inertia = pin.Inertia(lk.mass, desc.com_in_joint(i), desc.inertia_in_joint(i))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        model.addFrame(pin.Frame(f"link{i + 1}", jid, _se3(desc.link_in_joint(i)), pin.FrameType.BODY))
        parent = jid
    tool = desc.tool_inertial
    if tool.mass > 0.0:  # the tool's own body rides on the last joint
        model.appendBodyToJoint(
            parent,
            pin.Inertia(tool.mass, desc.tool_com_in_last_joint(), desc.tool_inertia_in_last_joint()),
            pin.SE3.Identity(),
        )
    model.addFrame(pin.Frame(FLANGE_FRAME, parent, _se3(desc.link_in_joint(desc.dof - 1)), pin.FrameType.OP_FRAME))
    model.addFrame(pin.Frame(TOOL_FRAME, parent, _se3(desc.tool_in_last_joint()), pin.FrameType.OP_FRAME))
    model.armature = desc.armature()
    model.gravity = pin.Motion(np.array(desc.gravity), np.zeros(3))
    return model


class Robot:
    """A manipulator's kinematic and dynamic model (Pinocchio) plus its description.

    Use :meth:`load` (or :func:`nasrem.load_robot`). Joint vectors are (N,) arrays [rad or m].
    """

    def __init__(self, model: pin.Model, description: RobotDescription | None, urdf_path: str | None = None):
        self.model = model
        self.data = model.createData()
        self.description = description
        self.urdf_path = urdf_path
        self.name = model.name
        self.dof = model.nv
        if model.nq != model.nv:
            raise ConfigError("robot", f"{self.name}: only 1-DOF revolute/prismatic joints are supported")
        self.flange_id = model.getFrameId(FLANGE_FRAME) if model.existFrame(FLANGE_FRAME) else len(model.frames) - 1
        self.tool_id = model.getFrameId(TOOL_FRAME) if model.existFrame(TOOL_FRAME) else self.flange_id
        if description is not None:
            self.viscous = description.viscous_friction()
            self.coulomb_pos, self.coulomb_neg = description.coulomb_friction()
            self.torque_limits = description.torque_limits()
            self.T_world_base = description.T_world_base.copy()
            self.T_flange_tool = description.T_flange_tool.copy()
        else:
            self.viscous = np.zeros(self.dof)
            self.coulomb_pos = np.zeros(self.dof)
            self.coulomb_neg = np.zeros(self.dof)
            self.torque_limits = np.asarray(model.effortLimit, dtype=float).copy()
            self.T_world_base = model.jointPlacements[1].homogeneous.copy()
            self.T_flange_tool = np.eye(4)
        # CRBA fills the upper triangle only: (lower, upper) index pairs to mirror it.
        lower = np.tril_indices(self.dof, -1)
        self._lower, self._upper = lower, (lower[1], lower[0])
        self.lower = np.asarray(model.lowerPositionLimit, dtype=float).copy()
        self.upper = np.asarray(model.upperPositionLimit, dtype=float).copy()

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def load(cls, name_or_path: str | Path | dict[str, Any]) -> Robot:
        """A shipped robot by name (``robots/<name>``), a robot YAML, URDF or MJCF file (or an overlay)
        by path, or a ``robot:`` mapping (:mod:`nasrem.description.robot_file`)."""
        return cls.from_description(RobotDescription.load(name_or_path))

    @classmethod
    def from_description(cls, desc: RobotDescription) -> Robot:
        return cls(build_pinocchio_model(desc), desc)

    @classmethod
    def from_urdf(cls, path: str | Path) -> Robot:
        """A robot from a URDF (its serial chain, through Pinocchio: :mod:`nasrem.description.robot_file`)."""
        return cls.from_description(RobotDescription.load(Path(path)))

    # ---- exports --------------------------------------------------------------------------------
    def _require_description(self, what: str) -> RobotDescription:
        if self.description is None:
            raise NasremError(f"{self.name}: {what} needs a robot description (loaded from {self.urdf_path})")
        return self.description

    def to_mjcf(self, options: MjcfOptions | None = None) -> str:
        """MJCF text of the simulated arm (see :mod:`nasrem.description.mjcf`; a URDF or MJCF robot's:
        its file through MuJoCo's compiler, :mod:`nasrem.description.mjcf_file`)."""
        desc = self._require_description("MJCF export")
        if desc.file is not None:
            from nasrem.description.mjcf_file import plant_spec

            return str(plant_spec(desc, options).to_xml())
        return to_mjcf(desc, options)

    def to_urdf(self) -> str:
        """URDF text of the robot (see :mod:`nasrem.description.urdf`; a URDF robot's: its file)."""
        desc = self._require_description("URDF export")
        if desc.file_kind == "urdf" and desc.file is not None:
            return Path(desc.file).read_text()
        return to_urdf(desc)

    # ---- kinematics (§4.1) ----------------------------------------------------------------------
    def _q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dof,):
            raise ValueError(f"{self.name}: expected a joint vector of shape ({self.dof},), got {q.shape}")
        return q

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        """4x4 pose of the tool frame in the world frame: T_w · A_1 ... A_N · T_ee."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.data.oMf[self.tool_id].homogeneous.copy()

    def frame_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """4x4 world poses of every link frame (``link1`` ... ``linkN``), the flange and the tool."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return {
            f.name: self.data.oMf[i].homogeneous.copy()
            for i, f in enumerate(self.model.frames)
            if f.name.startswith("link") or f.name in (FLANGE_FRAME, TOOL_FRAME)
        }

    def jacobian(self, q: np.ndarray, frame: str = "world") -> np.ndarray:
        """6xN geometric Jacobian of the tool frame, rows [v; ω].

        ``frame="world"``: velocity of the tool point and angular velocity in world axes;
        ``frame="end_effector"``: the same expressed in the tool frame's axes.
        """
        if frame not in JACOBIAN_FRAMES:
            raise ValueError(f"frame must be one of {', '.join(JACOBIAN_FRAMES)}, got {frame!r}")
        J = pin.computeFrameJacobian(self.model, self.data, self._q(q), self.tool_id, JACOBIAN_FRAMES[frame])
        return matrix(J, 6)

    # ---- dynamics (§4.2) ------------------------------------------------------------------------
    def inertia(self, q: np.ndarray) -> np.ndarray:
        """A(θ), NxN joint-space inertia including rotor inertia (armature J_m G²) [kg m²]."""
        M = pin.crba(self.model, self.data, self._q(q)).copy()
        M[self._lower] = M[self._upper]  # one indexed copy of the upper triangle
        return M

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(θ, θ̇), NxN, Christoffel form: b = C θ̇ and dA/dt - 2C is skew-symmetric."""
        return pin.computeCoriolisMatrix(self.model, self.data, self._q(q), self._q(qd)).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(θ): the joint torque that holds the arm still against gravity [N m or N]."""
        return pin.computeGeneralizedGravity(self.model, self.data, self._q(q)).copy()

    def friction(self, qd: np.ndarray) -> np.ndarray:
        """Friction torque acting on the joints, opposing motion [N m]:
        -(B G² θ̇ + |G| T_c(sign θ̇)), zero at θ̇ = 0."""
        qd = self._q(qd)
        coulomb = np.where(qd > 0, self.coulomb_pos, np.where(qd < 0, self.coulomb_neg, 0.0))
        return -(self.viscous * qd + coulomb)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ = A θ̈ + C θ̇ + g - friction(θ̇): the actuator torque that produces θ̈ (RNEA + armature)."""
        tau = pin.rnea(self.model, self.data, self._q(q), self._q(qd), self._q(qdd)).copy()
        return tau - self.friction(qd)

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """θ̈ produced by actuator torque τ, friction included (ABA with armature)."""
        tau_net = np.asarray(tau, dtype=float) + self.friction(qd)
        return pin.aba(self.model, self.data, self._q(q), self._q(qd), tau_net).copy()

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, dof={self.dof})"
