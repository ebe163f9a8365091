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
one Pinocchio forward pass per servo cycle (``computeJointJacobians`` + frame placement), then
3x3 / 6xN products.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from nasrem.errors import ConfigError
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
    """

    def __init__(self, robot: Robot, cz: CoordinateSystem) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.dof = robot.dof
        self.T = np.eye(4)
        self._T_world = np.eye(4)
        self.J = np.zeros((6, self.dof))
        self.J_flange = np.zeros((6, self.dof))
        self.z_dot = np.zeros(6)
        self.wrench = np.zeros(6)
        self._lever = np.zeros(3)
        self._skew = np.zeros((3, 3))
        self._tmp = np.zeros((3, self.dof))
        self.set_coordinates(cz)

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
        self.T_ee = cz.T_ee.copy()
        self.z_dot = np.zeros(cz.dim(self.dof))

    def update(self, q: np.ndarray, qd: np.ndarray, wrench_tool: np.ndarray | None = None) -> None:
        """Recompute T, J, ż (and the wrench in C_z when given) for the joint state (q, qd)."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, self.robot.flange_id)
        self.J_flange[:] = pin.getFrameJacobian(
            model, data, self.robot.flange_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        M_flange = data.oMf[self.robot.flange_id]
        R_f = M_flange.rotation
        # Tool pose in the reference frame: T_ref_world · T_world_flange · T_ee.
        T_world = self._T_world
        np.matmul(R_f, self.T_ee[:3, :3], out=T_world[:3, :3])
        np.matmul(R_f, self.T_ee[:3, 3], out=self._lever)  # flange → tool point, world axes
        T_world[:3, 3] = M_flange.translation + self._lever
        T = self.T
        np.matmul(self.T_ref_world, T_world, out=T)
        # Tool-point Jacobian (world axes): v_tool = v_flange - [lever]× ω.
        L = self._lever
        S = self._skew
        S[0, 1], S[0, 2], S[1, 0], S[1, 2], S[2, 0], S[2, 1] = -L[2], L[1], L[2], -L[0], -L[1], L[0]
        J = self.J
        np.matmul(S, self.J_flange[3:], out=self._tmp)
        np.subtract(self.J_flange[:3], self._tmp, out=J[:3])
        J[3:] = self.J_flange[3:]
        # Into C_z axes.
        if self.cz.kind == "end_effector":
            R = T[:3, :3]  # tool axes in the reference frame; J is in world axes
            R_tw = R.T @ self.R_ref_world
            np.matmul(R_tw, J[:3], out=self._tmp)
            J[:3] = self._tmp
            np.matmul(R_tw, J[3:], out=self._tmp)
            J[3:] = self._tmp
        else:
            np.matmul(self.R_ref_world, J[:3], out=self._tmp)
            J[:3] = self._tmp
            np.matmul(self.R_ref_world, J[3:], out=self._tmp)
            J[3:] = self._tmp
        if self.cz.kind == "joint":
            self.z_dot[:] = qd
        else:
            np.matmul(J, qd, out=self.z_dot)
        if wrench_tool is not None:
            self.wrench_in_cz(wrench_tool, out=self.wrench)

    def update_pose(self, q: np.ndarray) -> np.ndarray:
        """Only the tool pose ``T`` in C_z (one forward pass, no Jacobian); returns it."""
        pin.forwardKinematics(self.model, self.data, q)
        M_flange = pin.updateFramePlacement(self.model, self.data, self.robot.flange_id)
        T_world = self._T_world
        np.matmul(M_flange.rotation, self.T_ee[:3, :3], out=T_world[:3, :3])
        T_world[:3, 3] = M_flange.translation + M_flange.rotation @ self.T_ee[:3, 3]
        np.matmul(self.T_ref_world, T_world, out=self.T)
        return self.T

    def wrench_in_cz(self, wrench_tool: np.ndarray, out: np.ndarray) -> np.ndarray:
        """A wrench [f; m] measured in the tool frame, acting at the tool point, in C_z axes (§4.1.3).

        For ``end_effector`` (and ``joint``, where the wrench is reported in tool axes) it is unchanged;
        for ``world`` both parts are rotated into the reference frame (same point of application).
        """
        if self.cz.kind == "world":
            R = self.T[:3, :3]
            np.matmul(R, wrench_tool[:3], out=out[:3])
            np.matmul(R, wrench_tool[3:], out=out[3:])
        else:
            out[:] = wrench_tool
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
