"""Kinematics in the selected coordinate system C_z (NIST TN 1258 §2.2 table 2, §2.4.3, §4.1).

The choices of C_z (and of the operator's C_o) are

- ``joint``: commands in joint space: z = θ, ż = θ̇, the Jacobian is the identity;
- ``end_effector`` (T_ee): a Cartesian system fixed at the frame T_ee from the last link frame (the
  flange): ż is the tool twist [v; ω] expressed in the tool frame's own axes (commands like "move along
  the tool's z axis");
- ``world`` (T_w, T_ee): a Cartesian system with relation T_w to the robot base: z is the tool pose in
  that frame, ż its twist [v; ω] in that frame's axes.

T_w is the pose of the robot base in the C_z reference frame; T_ee the tool frame in the flange frame.
Both default to the robot description's base and tool, and may be changed at run time (they are
constant transforms appended to the kinematic chain, §4.1.2), without rebuilding the model.

:class:`CzKinematics` computes z, ż, the Jacobian in C_z and the wrench in C_z into preallocated arrays:
one Pinocchio forward pass per servo cycle (``computeJointJacobians`` + frame placement) at a tool
frame of its own, then the 3x3 rotations into C_z where the reference frame is not the robot's world.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from nasrem.errors import ConfigError
from nasrem.wm.dynamics import matrix
from nasrem.wm.robot import Robot

COORDINATE_SYSTEMS = ("joint", "end_effector", "world")


@dataclass(frozen=True)
class CoordinateSystem:
    """C_z or C_o: ``kind`` one of :data:`COORDINATE_SYSTEMS`, T_w (4x4, base in the reference frame),
    T_ee (4x4, tool in the flange frame)."""

    kind: str
    T_w: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_ee: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        if self.kind not in COORDINATE_SYSTEMS:
            raise ConfigError("C_z", f"{self.kind!r} is not one of {', '.join(COORDINATE_SYSTEMS)}")

    @classmethod
    def for_robot(
        cls, robot: Robot, kind: str, T_w: np.ndarray | None = None, T_ee: np.ndarray | None = None
    ) -> CoordinateSystem:
        """C_z with the robot description's base and tool unless given."""
        return cls(
            kind,
            robot.T_world_base.copy() if T_w is None else np.asarray(T_w, dtype=float),
            robot.T_flange_tool.copy() if T_ee is None else np.asarray(T_ee, dtype=float),
        )

    def dim(self, dof: int) -> int:
        """Size of z and ż: N for ``joint``, 6 for the Cartesian systems."""
        return dof if self.kind == "joint" else 6


def skew(v: np.ndarray) -> np.ndarray:
    """The 3x3 matrix [v]× with [v]× u = v × u."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class CzKinematics:
    """Servo-rate kinematics in C_z on a robot's Pinocchio model, preallocated.

    After :meth:`update` (q [rad|m], qd [rad/s|m/s], optional wrist wrench in the tool frame [N, N m]):

    - ``T``: 4x4 tool pose in the C_z reference frame (world kind) or the robot's world frame,
    - ``J``: 6xN tool Jacobian in C_z axes (world: reference-frame axes; end_effector: tool axes;
      joint: the 6xN world Jacobian is still kept, the C_z Jacobian is the identity),
    - ``z_dot``: ż (6,) for the Cartesian systems ([v; ω]), or θ̇ for ``joint``,
    - ``wrench``: the wrist wrench [f; m] at the tool point in C_z axes.

    The C_z tool point is a frame of its own (``cz_tool``, at flange · T_ee) in a private copy of the
    robot's model, so Pinocchio gives its pose and its Jacobian directly (``LOCAL`` for the tool axes,
    ``LOCAL_WORLD_ALIGNED`` for world axes): a run-time T_ee moves that frame, not the robot's model.
    The reference-frame rotation R_ref_world is skipped when it is the identity (T_w at the robot's
    base, the default).
    """

    TOOL_FRAME = "cz_tool"

    def __init__(
        self, robot: Robot, cz: CoordinateSystem, out_T: np.ndarray | None = None, out_J: np.ndarray | None = None
    ) -> None:
        """``out_T`` (4 x 4) and ``out_J`` (6 x N): arrays T and J are computed into (e.g. a record's
        fields, so that nothing is copied after); default: its own."""
        self.robot = robot
        self.model = pin.Model(robot.model)  # a copy: its cz_tool frame moves with T_ee
        flange = self.model.frames[robot.flange_id]
        self.frame_id = self.model.addFrame(
            pin.Frame(self.TOOL_FRAME, flange.parentJoint, flange.placement, pin.FrameType.OP_FRAME)
        )
        self.data = self.model.createData()
        self.dof = robot.dof
        if out_T is not None and out_T.shape != (4, 4):
            raise ValueError(f"out_T: expected a (4, 4) array, got {out_T.shape}")
        if out_J is not None and out_J.shape != (6, self.dof):
            raise ValueError(f"out_J: expected a (6, {self.dof}) array, got {out_J.shape}")
        self.T = np.eye(4) if out_T is None else out_T
        self.T[...] = np.eye(4)
        self._T_world = np.eye(4)
        self.J = np.zeros((6, self.dof)) if out_J is None else out_J
        self.z_dot = np.zeros(6)
        self.wrench = np.zeros(6)
        self._R_world_tool, self._p_world_tool = self._placement_views()
        self.set_coordinates(cz)

    def _placement_views(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Views of the tool frame's rotation and translation inside ``data.oMf``, which every frame
        placement update refreshes in place (read without building an SE3 and its arrays per cycle).
        (None, None) when this Pinocchio's bindings return copies instead: the update then reads the
        SE3 that ``updateFramePlacement`` returns."""
        oMf = self.data.oMf[self.frame_id]
        R, p = oMf.rotation, oMf.translation
        q = 0.5 * (self.robot.lower.clip(-3.0, 3.0) + self.robot.upper.clip(-3.0, 3.0)) + 0.3
        pin.forwardKinematics(self.model, self.data, q)
        M = pin.updateFramePlacement(self.model, self.data, self.frame_id)
        live = np.array_equal(R, M.rotation) and np.array_equal(p, M.translation) and not np.array_equal(R, np.eye(3))
        return (R, p) if live else (None, None)

    def set_coordinates(self, cz: CoordinateSystem) -> None:
        """Select C_z (not in the servo cycle: it is a parameter change)."""
        self.cz = cz
        # Reference frame ← Pinocchio world: T_ref_world = T_w · T_world_base⁻¹ (identity by default).
        T_wb = self.robot.T_world_base
        T_wb_inv = np.eye(4)
        T_wb_inv[:3, :3] = T_wb[:3, :3].T
        T_wb_inv[:3, 3] = -T_wb[:3, :3].T @ T_wb[:3, 3]
        self.T_ref_world = cz.T_w @ T_wb_inv
        self.R_ref_world = self.T_ref_world[:3, :3].copy()
        self._ref_is_world = bool(np.array_equal(self.T_ref_world, np.eye(4)))
        # Views of the pose the frame placement is written into (slicing per cycle builds new arrays).
        T = self.T if self._ref_is_world else self._T_world
        self._T_rotation, self._T_translation = T[:3, :3], T[:3, 3]
        self.T_ee = cz.T_ee.copy()
        flange = self.model.frames[self.robot.flange_id]
        self.model.frames[self.frame_id].placement = flange.placement * pin.SE3(np.ascontiguousarray(self.T_ee))
        # end_effector: tool axes, Pinocchio's LOCAL Jacobian (R_ref_world cancels out); else world axes.
        self._frame_axes = (
            pin.ReferenceFrame.LOCAL if cz.kind == "end_effector" else pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        self._rotate_J = cz.kind != "end_effector" and not self._ref_is_world
        self._joint = cz.kind == "joint"
        self._world = cz.kind == "world"
        self.z_dot = np.zeros(cz.dim(self.dof))

    def _set_pose(self, M: pin.SE3) -> None:
        """T = T_ref_world · T_world_tool, from the tool frame's placement just updated (M)."""
        R, p = self._R_world_tool, self._p_world_tool
        if R is None or p is None:
            R, p = M.rotation, M.translation
        self._T_rotation[...] = R
        self._T_translation[...] = p
        if not self._ref_is_world:
            np.dot(self.T_ref_world, self._T_world, out=self.T)

    def update(self, q: np.ndarray, qd: np.ndarray, wrench_tool: np.ndarray | None = None) -> None:
        """Recompute T, J, ż (and the wrench in C_z when given) for the joint state (q, qd)."""
        model, data, fid = self.model, self.data, self.frame_id
        pin.computeJointJacobians(model, data, q)
        self._set_pose(pin.updateFramePlacement(model, data, fid))
        J = self.J
        if self._rotate_J:
            J_world = matrix(pin.getFrameJacobian(model, data, fid, self._frame_axes), 6)
            np.dot(self.R_ref_world, J_world[:3], out=J[:3])
            np.dot(self.R_ref_world, J_world[3:], out=J[3:])
        else:
            J[...] = matrix(pin.getFrameJacobian(model, data, fid, self._frame_axes), 6)
        if self._joint:
            self.z_dot[...] = qd
        else:
            np.dot(J, qd, out=self.z_dot)
        if wrench_tool is not None:
            self.wrench_in_cz(wrench_tool, out=self.wrench)

    @property
    def T_world(self) -> np.ndarray:
        """The C_z tool point's pose in the robot's world frame after :meth:`update` (a view, 4x4)."""
        return self.T if self._ref_is_world else self._T_world

    def update_pose(self, q: np.ndarray) -> np.ndarray:
        """Only the tool pose ``T`` in C_z (one forward pass, no Jacobian); returns it."""
        pin.forwardKinematics(self.model, self.data, q)
        self._set_pose(pin.updateFramePlacement(self.model, self.data, self.frame_id))
        return self.T

    def wrench_in_cz(self, wrench_tool: np.ndarray, out: np.ndarray) -> np.ndarray:
        """A wrench [f; m] measured in the tool frame, acting at the tool point, in C_z axes (§4.1.3).

        For ``end_effector`` (and ``joint``, where the wrench is reported in tool axes) it is unchanged;
        for ``world`` both parts are rotated into the reference frame (same point of application).
        """
        if self._world:
            R = self.T[:3, :3]
            np.dot(R, wrench_tool[:3], out=out[:3])
            np.dot(R, wrench_tool[3:], out=out[3:])
        else:
            out[...] = wrench_tool
        return out


def solve_ik(
    kin: CzKinematics,
    T_target: np.ndarray,
    q_seed: np.ndarray,
    tol: float = 1e-10,
    max_iter: int = 500,
    damping: float = 1e-6,
) -> np.ndarray:
    """Joint positions whose tool pose in C_z is ``T_target`` (4x4), by damped Newton steps from a seed.

    Used off the servo path (initial configurations of Cartesian runs). Raises
    :class:`~nasrem.errors.KinematicsError` when it does not converge (unreachable pose, bad seed).
    """
    from nasrem.errors import KinematicsError

    q = np.asarray(q_seed, dtype=float).copy()
    lo, hi = kin.robot.lower, kin.robot.upper
    err = np.zeros(6)
    zero = np.zeros(kin.dof)
    for _ in range(max_iter):
        kin.update(q, zero)
        T = kin.T
        err[:3] = T_target[:3, 3] - T[:3, 3]
        err[3:] = pin.log3(T_target[:3, :3] @ T[:3, :3].T)
        if np.linalg.norm(err) < tol:
            return q
        J = kin.J
        if kin.cz.kind == "end_effector":  # the update's J is in tool axes; the error is in world axes
            R = T[:3, :3]
            J = np.vstack([R @ J[:3], R @ J[3:]])
        lam = damping + 1e-3 * float(err @ err)  # Levenberg-Marquardt: damp more while far away
        dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(6), err)
        step = np.abs(dq).max()
        if step > 0.2:  # [rad] keep Newton steps in the region where the linearisation holds
            dq *= 0.2 / step
        q = np.clip(q + dq, lo, hi)
    raise KinematicsError(f"inverse kinematics did not converge (residual {np.linalg.norm(err):.2e})")
