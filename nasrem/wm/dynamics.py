"""Dynamics support (NIST TN 1258 §4.2): the joint-space model terms the executor needs.

The note names two forms of the dynamic model World Modeling supplies (§4.2, fig. 7):

- the *forward terms* of τ = A(θ) θ̈ + b(θ, θ̇) + g(θ): the inertia matrix A, the Coriolis/centrifugal
  matrix C with b = C θ̇, the gravity torque g, and the friction torque of the actuator model;
- the *single torque* τ_model(θ_d, θ̇_d, θ̈_d) that makes the desired move, for feedforward control
  (§4.3, fig. 8).

Everything comes from Pinocchio's recursive algorithms on the robot's model: CRBA for A (which includes
the rotor inertia J_m G² as ``model.armature``), ``computeCoriolisMatrix`` for C (Christoffel form, so
dA/dt - 2C is skew-symmetric), ``computeGeneralizedGravity`` for g and RNEA for τ_model. Friction is the
description's actuator model (``robot-parameters.md``): the torque acting on the joints,
τ_f(θ̇) = -(B G² θ̇ + |G| T_c(sign θ̇)), zero at θ̇ = 0; it opposes motion, so a controller compensates
it by *subtracting* it: τ_model = RNEA(θ_d, θ̇_d, θ̈_d) - τ_f(θ̇_d).

Units: joint positions [rad] (or [m] for prismatic joints), torques [N m] (or [N]), A [kg m²].

:class:`DynamicsSupport` holds one Pinocchio ``Data`` and preallocated output arrays, for the dynamics
support process (every 10-16 ms, §4.2). The free functions return fresh arrays for analysis and tests.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from nasrem.wm.kernels import coulomb_viscous_friction

if TYPE_CHECKING:
    from nasrem.wm.robot import Robot


def matrix(M: np.ndarray, rows: int) -> np.ndarray:
    """A Pinocchio matrix of ``rows`` rows as a 2-D array (a view): its bindings return a matrix of one
    column as a 1-D array, so a 1-DOF arm's 6x1 Jacobian would arrive as a 6-vector (and its 1x10 torque
    regressor as a 10-vector)."""
    return M.reshape(rows, -1)


def check_joint_vector(name: str, x: np.ndarray, dof: int) -> np.ndarray:
    """``x`` as a float (dof,) array; ValueError naming ``name`` and the shapes otherwise."""
    a = np.asarray(x, dtype=float)
    if a.shape != (dof,):
        raise ValueError(f"{name}: expected a joint vector of shape ({dof},), got {a.shape}")
    return a


class FrictionModel:
    """The actuator friction torque acting on the joints [N m], computed without allocating.

    τ_f(θ̇) = -(B G² θ̇ + c(θ̇)) with c = |G| T_c+ for θ̇ > 0, |G| T_c- (< 0) for θ̇ < 0, 0 at θ̇ = 0.

    With ``smoothing_rad_s`` > 0 the sign is tanh(θ̇ / smoothing): a compensation at a planned velocity
    then fades in through zero speed instead of stepping to the full Coulomb torque for a joint that
    barely moves (which a Cartesian set point's joint rates J⁻¹ ż_d do for some joints all the time).
    """

    def __init__(
        self, viscous: np.ndarray, coulomb_pos: np.ndarray, coulomb_neg: np.ndarray, smoothing_rad_s: float = 0.0
    ) -> None:
        self.viscous = np.array(viscous, dtype=float)
        self.coulomb_pos = np.array(coulomb_pos, dtype=float)
        self.coulomb_neg = np.array(coulomb_neg, dtype=float)
        n = self.viscous.shape[0]
        if self.coulomb_pos.shape != (n,) or self.coulomb_neg.shape != (n,):
            raise ValueError(
                f"friction: viscous {self.viscous.shape}, coulomb_pos {self.coulomb_pos.shape} and "
                f"coulomb_neg {self.coulomb_neg.shape} must all have shape ({n},)"
            )
        # c(θ̇) = sym · sign θ̇ + asym · |sign θ̇|, with sym, asym the odd and even parts of the Coulomb pair
        self._sym = 0.5 * (self.coulomb_pos - self.coulomb_neg)
        self._asym = 0.5 * (self.coulomb_pos + self.coulomb_neg)
        self.has_friction = bool(np.any(self.viscous != 0) or np.any(self._sym != 0) or np.any(self._asym != 0))
        self._sign = np.zeros(n)
        self._tmp = np.zeros(n)
        # The terms' coefficients negated once: -(a + b + c) = (-a) + (-b) + (-c) exactly (IEEE rounding
        # is symmetric), one ufunc call fewer per cycle.
        self._neg_sym, self._neg_asym, self._neg_viscous = -self._sym, -self._asym, -self.viscous
        self._inv_smoothing = 1.0 / smoothing_rad_s if smoothing_rad_s > 0.0 else 0.0

    @classmethod
    def of(cls, robot: Robot, smoothing_rad_s: float = 0.0) -> FrictionModel:
        return cls(robot.viscous, robot.coulomb_pos, robot.coulomb_neg, smoothing_rad_s)

    def compute(self, qd: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Friction torque at joint velocity ``qd`` [rad/s] into ``out`` (N,) [N m]; returns ``out``."""
        if not self.has_friction:
            out[:] = 0.0
            return out
        if not self._inv_smoothing:  # one compiled call (nasrem.wm.kernels), the same sums in the same order
            coulomb_viscous_friction(qd, self._neg_sym, self._neg_asym, self._neg_viscous, out)
            return out
        np.multiply(qd, self._inv_smoothing, out=self._sign)
        np.tanh(self._sign, out=self._sign)  # (numpy's tanh: its SIMD kernels decide the last bits)
        np.multiply(self._neg_sym, self._sign, out=out)
        np.abs(self._sign, out=self._sign)
        np.multiply(self._neg_asym, self._sign, out=self._tmp)
        out += self._tmp
        np.multiply(self._neg_viscous, qd, out=self._tmp)
        out += self._tmp
        return out


class DynamicsSupport:
    """Preallocated joint-space dynamics terms of one robot (§4.2), for the dynamics support process.

    After :meth:`update` (measured state θ, θ̇):

    - ``A``  (N, N) joint-space inertia including rotor inertia, symmetrised [kg m²],
    - ``C``  (N, N) Coriolis/centrifugal matrix (Christoffel form) [kg m²/s],
    - ``b``  (N,) = C θ̇, Coriolis and centrifugal torque [N m],
    - ``g``  (N,) gravity torque, the torque that holds the arm still [N m],
    - ``friction`` (N,) friction torque acting on the joints at θ̇ [N m] (opposes motion).

    After :meth:`compute_tau_model` (desired θ_d, θ̇_d, θ̈_d): ``tau_model`` (N,) = RNEA(θ_d, θ̇_d, θ̈_d)
    - friction(θ̇_d) [N m], the single feedforward torque of §4.3 fig. 8. The arrays are overwritten in
    place by every call; a reader that keeps them copies them (the process writes them to its record).

    The object owns its own Pinocchio ``Data``, so it never disturbs ``robot.data``.
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.dof = n = robot.dof
        self.A = np.zeros((n, n))
        self.C = np.zeros((n, n))
        self.b = np.zeros(n)
        self.g = np.zeros(n)
        self.friction = np.zeros(n)
        self.tau_model = np.zeros(n)
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self._friction_model = FrictionModel.of(robot)
        self._friction_d = np.zeros(n)
        self._lower = np.tril_indices(n, -1)
        self._crba_fills_lower = self._check_crba_fills_lower()

    def _check_crba_fills_lower(self) -> bool:
        """Whether this Pinocchio's CRBA writes the whole symmetric M (4.x does) or only its upper triangle."""
        self.data.M[:, :] = np.nan
        pin.crba(self.model, self.data, pin.neutral(self.model))
        M = self.data.M
        return bool(np.all(np.isfinite(M)) and np.array_equal(M, M.T))

    def update(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        q_d: np.ndarray | None = None,
        qd_d: np.ndarray | None = None,
        qdd_d: np.ndarray | None = None,
    ) -> None:
        """Forward terms at the measured state (θ [rad], θ̇ [rad/s]); τ_model as well when the desired
        state (θ_d, θ̇_d, θ̈_d) is given (all three or none)."""
        n = self.dof
        np.copyto(self.q, check_joint_vector("q", q, n))
        np.copyto(self.qd, check_joint_vector("qd", qd, n))
        model, data = self.model, self.data
        pin.crba(model, data, self.q)
        M = data.M
        np.copyto(self.A, M)
        if not self._crba_fills_lower:  # symmetrise from the upper triangle, CRBA's guaranteed part
            self.A[self._lower] = M.T[self._lower]
        pin.computeCoriolisMatrix(model, data, self.q, self.qd)
        np.copyto(self.C, data.C)
        np.matmul(self.C, self.qd, out=self.b)
        pin.computeGeneralizedGravity(model, data, self.q)
        np.copyto(self.g, data.g)
        self._friction_model.compute(self.qd, self.friction)
        if q_d is None and qd_d is None and qdd_d is None:
            return
        if q_d is None or qd_d is None or qdd_d is None:
            raise ValueError("τ_model needs all of q_d, qd_d and qdd_d (or none)")
        self.compute_tau_model(q_d, qd_d, qdd_d)

    def compute_tau_model(self, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        """τ_model(θ_d, θ̇_d, θ̈_d) = RNEA - friction(θ̇_d) [N m] into ``tau_model``; returns it."""
        n = self.dof
        q_d = check_joint_vector("q_d", q_d, n)
        qd_d = check_joint_vector("qd_d", qd_d, n)
        qdd_d = check_joint_vector("qdd_d", qdd_d, n)
        pin.rnea(self.model, self.data, q_d, qd_d, qdd_d)
        self._friction_model.compute(qd_d, self._friction_d)
        np.subtract(self.data.tau, self._friction_d, out=self.tau_model)
        return self.tau_model

    def inertia_time_derivative(self, out: np.ndarray | None = None) -> np.ndarray:
        """dA/dt = C + Cᵀ at the last :meth:`update` state [kg m²/s] (the Christoffel-form identity)."""
        out = np.empty((self.dof, self.dof)) if out is None else out
        np.add(self.C, self.C.T, out=out)
        return out


# ---- free functions (fresh arrays; for analysis, tests and the benchmark) --------------------------
def coriolis_torque(robot: Robot, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """b(θ, θ̇) = C(θ, θ̇) θ̇ [N m] (Pinocchio's nonLinearEffects minus gravity)."""
    return robot.coriolis(q, qd) @ check_joint_vector("qd", qd, robot.dof)


def tau_model(robot: Robot, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
    """τ_model(θ_d, θ̇_d, θ̈_d) = A θ̈_d + C θ̇_d + g - friction(θ̇_d) [N m] (= ``robot.inverse_dynamics``)."""
    return robot.inverse_dynamics(q_d, qd_d, qdd_d)
