"""The operator's set point between joint and Cartesian space, for job assignment (§2.2, §2.4.1, §4.1.2).

When the operator's C_o and the plan are in different spaces, job assignment maps z_0, ż_0, z̈_0 with the
world model's kinematics and inverse (:mod:`nasrem.wm.kinematics`, :mod:`nasrem.wm.inverses`), at the
set point rather than at the measured state:

- **joint C_o on a Cartesian plan** (:class:`JointToCartesian`): T_0 = FK(θ_0) in C_z, ż_0 = J θ̇_0,
  z̈_0 = J θ̈_0 + J̇ θ̇_0 (J̇ θ̇ as Pinocchio's classical frame acceleration at θ̈ = 0);
- **Cartesian C_o on a joint plan** (:class:`CartesianToJoint`): differential inverse kinematics that
  follows the operator's pose (in the directions R_o selects; the plan's FK in the others), one
  Newton step per servo cycle from the last mapped θ with the singularity-robust inverse J⁺:
  θ ← θ + J⁺ e(T_t, FK(θ)) + N (θ_plan − θ), θ̇ = J⁺ ẋ_t + N θ̇_plan, θ̈ = J⁺ (ẍ_t − J̇ θ̇) + N θ̈_plan,
  where N = I − J⁺ J leaves a redundant arm's self-motion to the plan. The operator's set points are
  shaped (rate and acceleration limited, nasrem.operator.input_shaping), so one step a cycle keeps up.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nasrem.wm.control import pose_error
from nasrem.wm.inverses import InverseSupport
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics
from nasrem.wm.robot import Robot


class _Bias:
    """J̇ θ̇ of a C_z kinematics' tool point [a; α] in the reference frame's axes (θ̈ = 0)."""

    def __init__(self, kin: CzKinematics) -> None:
        self.kin = kin
        self.zero = np.zeros(kin.dof)
        self.out = np.zeros(6)

    def compute(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        k = self.kin
        pin.forwardKinematics(k.model, k.data, q, qd, self.zero)
        a = pin.getFrameClassicalAcceleration(k.model, k.data, k.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        R = k.R_ref_world
        self.out[:3] = R @ a.linear
        self.out[3:] = R @ a.angular
        return self.out


class JointToCartesian:
    """A joint set point as the tool's pose, twist and acceleration in C_z (module docstring)."""

    def __init__(self, robot: Robot, cz: CoordinateSystem) -> None:
        self.kin = CzKinematics(robot, cz)
        self.bias = _Bias(self.kin)
        self.T = np.eye(4)
        self.xd = np.zeros(6)
        self.xdd = np.zeros(6)

    def set_coordinates(self, cz: CoordinateSystem) -> None:
        self.kin.set_coordinates(cz)

    def map(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        k = self.kin
        k.update(q, qd)
        self.T[:] = k.T
        self.xd[:] = k.z_dot
        np.dot(k.J, qdd, out=self.xdd)
        self.xdd += self.bias.compute(q, qd)


class CartesianToJoint:
    """A Cartesian target (in the world system ``co``) followed by joint set points (module docstring).

    Args:
        robot: the arm's model.
        co: the Cartesian system the targets are in (C_o, world kind).
        w0, lambda_max: the singularity-robust inverse's threshold and damping (``wm.kinematics``).
    """

    def __init__(self, robot: Robot, co: CoordinateSystem, w0: float, lambda_max: float) -> None:
        self.kin = CzKinematics(robot, co)
        self.bias = _Bias(self.kin)
        self.inverse = InverseSupport(6, robot.dof, w0=w0, lambda_max=lambda_max)
        self._plan = JointToCartesian(robot, co)  # the plan's set point in ``co``
        n = robot.dof
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self.qdd = np.zeros(n)
        self.started = False
        self._e = np.zeros(6)
        self._x = np.zeros(6)
        #: The plan's pose, twist and acceleration in ``co`` at the last :meth:`plan_in_co` (a baseline
        #: for the directions the operator leaves free).
        self.T_plan, self.xd_plan, self.xdd_plan = self._plan.T, self._plan.xd, self._plan.xdd

    def plan_in_co(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        """The plan's joint set point as a pose, twist and acceleration in ``co`` (the baseline)."""
        self._plan.map(q, qd, qdd)
        if not self.started:  # the first mapping starts where the plan is
            self.q[:] = q
            self.started = True

    def map(
        self,
        T_t: np.ndarray,
        xd_t: np.ndarray,
        xdd_t: np.ndarray,
        q_plan: np.ndarray,
        qd_plan: np.ndarray,
        qdd_plan: np.ndarray,
    ) -> None:
        """One step toward the target (T_t, ẋ_t, ẍ_t in ``co``): θ, θ̇, θ̈ into ``q``, ``qd``, ``qdd``."""
        k, inv = self.kin, self.inverse
        k.update(self.q, self.qd)
        inv.update(k.J)
        pose_error(k.T, T_t, out=self._e)  # (world-axes position and rotation error, T_t from T)
        q = self.q
        q += inv.J_inv @ self._e
        q += inv.N @ (q_plan - q)
        k.update(q, self.qd)  # the rates at the new θ (J changes by a step's worth: 1e-3 of θ̇ otherwise)
        inv.update(k.J)
        np.dot(inv.J_inv, xd_t, out=self.qd)
        self.qd += inv.N @ qd_plan
        np.subtract(xdd_t, self.bias.compute(q, self.qd), out=self._x)
        np.dot(inv.J_inv, self._x, out=self.qdd)
        self.qdd += inv.N @ qdd_plan
