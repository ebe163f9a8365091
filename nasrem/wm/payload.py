"""Payload estimation for adaptive control (NIST TN 1258 §2.4.3): mass and centre of mass of the tool load.

The executor sends World Modeling τ_act, the actuator torque it applied in the last cycle (§2.4.3). With
the measured θ, θ̇ and θ̈ (θ̈ e.g. from filtered finite differences of θ̇), the torque the nominal model
does not explain,

    y = τ_act - τ_nominal(θ, θ̇, θ̈),   τ_nominal = RNEA(θ, θ̇, θ̈) - friction(θ̇),

is the payload's, rigidly attached to the last link: it adds Δπ to the last body's 10 inertial
parameters, and τ = Y(θ, θ̇, θ̈) π is linear in them (Pinocchio's ``computeJointTorqueRegressor``), so

    y = Y_N(θ, θ̇, θ̈) Δπ,   Δπ = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]

with Y_N the last body's 10 columns, c the payload's centre of mass and I its inertia about the last
joint's origin, both in the last joint's frame. :class:`PayloadEstimator` fits Δπ online by recursive
least squares with exponential forgetting (factor λ: memory ≈ 1/(1-λ) updates), so it follows a payload
that changes. ``estimate_inertia=False`` fits only m and m c (4 parameters) and treats the payload as a
point mass: its inertia m (|c|² I - c cᵀ), from the current estimate, is removed from y before each update.

Covariance windup: with forgetting, directions the motion does not excite grow by 1/λ each update; the
covariance is not inflated further once its trace exceeds ``covariance_limit``.

Reported in the tool frame (T_ee of the description): ``mass_kg`` [kg], ``com_m`` (3,) [m], as
:class:`nasrem.description.mjcf.MjcfOptions` ``payload_com_m`` gives them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from nasrem.wm.dynamics import FrictionModel, check_joint_vector

if TYPE_CHECKING:
    from nasrem.wm.robot import Robot

N_INERTIAL = 10  # Pinocchio's dynamic parameters per body


class PayloadEstimator:
    """Recursive least-squares estimate of the tool payload (see the module docstring).

    ``forgetting`` λ in (0, 1]; ``initial_covariance`` P0 (scalar: P0 I) of the parameter estimate
    [kg², (kg m)², (kg m²)²]; ``include_friction`` subtracts the model's friction from τ_act (the
    model's actuator friction must then match the arm's); ``covariance_limit`` bounds trace(P).
    """

    def __init__(
        self,
        robot: Robot,
        forgetting: float = 0.999,
        initial_covariance: float = 1e2,
        estimate_inertia: bool = True,
        include_friction: bool = True,
        covariance_limit: float = 1e6,
    ) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting factor must be in (0, 1], got {forgetting}")
        if not (math.isfinite(initial_covariance) and initial_covariance > 0):
            raise ValueError(f"initial_covariance must be finite and > 0, got {initial_covariance}")
        if not covariance_limit > 0:
            raise ValueError(f"covariance_limit must be > 0, got {covariance_limit}")
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.dof = n = robot.dof
        self.forgetting = float(forgetting)
        self.initial_covariance = float(initial_covariance)
        self.estimate_inertia = estimate_inertia
        self.include_friction = include_friction
        self.covariance_limit = float(covariance_limit)
        self.n_params = p = N_INERTIAL if estimate_inertia else 4
        self._cols = slice(N_INERTIAL * (n - 1), N_INERTIAL * (n - 1) + N_INERTIAL)
        tool = self.model.frames[robot.tool_id]
        if tool.parentJoint != self.model.njoints - 1:
            raise ValueError(f"{robot.name}: the tool frame must be attached to the last joint for payload estimation")
        self.T_joint_tool = tool.placement.homogeneous.copy()  # tool frame in the last joint's frame
        self.theta = np.zeros(p)
        self.P = np.eye(p) * self.initial_covariance
        self.samples = 0
        self.residual = np.zeros(n)  # y - Y θ before the last update [N m]
        self._friction_model = FrictionModel.of(robot)
        self._friction = np.zeros(n)
        self._y = np.zeros(n)
        self._Y = np.zeros((n, p))
        self._Yfull = np.zeros((n, N_INERTIAL))
        self._PYt = np.zeros((p, n))
        self._S = np.zeros((n, n))
        self._K = np.zeros((p, n))
        self._KYP = np.zeros((p, p))

    def reset(self) -> None:
        """Forget everything: zero payload, covariance P0."""
        self.theta[:] = 0.0
        self.P[:] = np.eye(self.n_params) * self.initial_covariance
        self.samples = 0

    def update(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray) -> None:
        """One RLS step from θ [rad], θ̇ [rad/s], θ̈ [rad/s²] and the applied τ_act [N m] of that instant."""
        n = self.dof
        q = check_joint_vector("q", q, n)
        qd = check_joint_vector("qd", qd, n)
        qdd = check_joint_vector("qdd", qdd, n)
        tau = check_joint_vector("tau", tau, n)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))):
            raise ValueError("payload update: q, qd and qdd must be finite")
        if not np.all(np.isfinite(tau)):
            raise ValueError("payload update: tau must be finite")
        model, data = self.model, self.data
        pin.rnea(model, data, q, qd, qdd)
        np.subtract(tau, data.tau, out=self._y)
        if self.include_friction:
            self._y += self._friction_model.compute(qd, self._friction)
        Y = pin.computeJointTorqueRegressor(model, data, q, qd, qdd)
        np.copyto(self._Yfull, Y[:, self._cols])
        if self.estimate_inertia:
            np.copyto(self._Y, self._Yfull)
        else:
            np.copyto(self._Y, self._Yfull[:, :4])
            self._y -= self._Yfull[:, 4:] @ self._point_mass_inertia()
        # RLS: K = P Yᵀ (λ I + Y P Yᵀ)⁻¹, θ += K (y - Y θ), P = (P - K Y P) / λ.
        lam = self.forgetting
        np.matmul(self.P, self._Y.T, out=self._PYt)
        np.matmul(self._Y, self._PYt, out=self._S)
        self._S[np.diag_indices(n)] += lam
        self._K[:] = np.linalg.solve(self._S, self._PYt.T).T
        np.subtract(self._y, self._Y @ self.theta, out=self.residual)
        self.theta += self._K @ self.residual
        np.matmul(self._K, self._PYt.T, out=self._KYP)
        self.P -= self._KYP
        self.P += self.P.T
        self.P *= 0.5
        if np.trace(self.P) < self.covariance_limit:
            self.P /= lam
        self.samples += 1

    def _point_mass_inertia(self) -> np.ndarray:
        """[Ixx, Ixy, Iyy, Ixz, Iyz, Izz] of a point mass at the current estimate, about the joint origin."""
        m, h = self.theta[0], self.theta[1:4]
        if abs(m) < 1e-9:
            return np.zeros(6)
        I = (h @ h * np.eye(3) - np.outer(h, h)) / m  # m (|c|² I - c cᵀ), c = h / m
        return np.array([I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])

    # ---- estimates --------------------------------------------------------------------------------
    @property
    def mass_kg(self) -> float:
        """Estimated payload mass [kg]."""
        return float(self.theta[0])

    @property
    def first_moment_joint(self) -> np.ndarray:
        """m c in the last joint's frame [kg m]."""
        return self.theta[1:4].copy()

    @property
    def com_m(self) -> np.ndarray:
        """Estimated centre of mass in the tool frame [m] (zeros while the mass estimate is ~0)."""
        m = self.theta[0]
        if abs(m) < 1e-6:
            return np.zeros(3)
        c_joint = self.theta[1:4] / m
        R, t = self.T_joint_tool[:3, :3], self.T_joint_tool[:3, 3]
        return R.T @ (c_joint - t)

    @property
    def covariance(self) -> np.ndarray:
        """Covariance P of the parameter estimate (copy), ordered as the module docstring's Δπ."""
        return self.P.copy()

    @property
    def mass_std_kg(self) -> float:
        """√P_mm: the estimate's own standard deviation of the mass (scaled by the unknown noise) [kg]."""
        return math.sqrt(max(float(self.P[0, 0]), 0.0))

    @property
    def inertia_joint(self) -> np.ndarray | None:
        """3x3 payload inertia about the last joint's origin, joint axes [kg m²] (None if not estimated)."""
        if not self.estimate_inertia:
            return None
        xx, xy, yy, xz, yz, zz = self.theta[4:10]
        return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])

    @property
    def parameters(self) -> np.ndarray:
        """The estimated Δπ (copy) in Pinocchio's order (4 or 10 entries)."""
        return self.theta.copy()
