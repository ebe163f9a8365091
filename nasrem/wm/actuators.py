"""From actuator space to joint space (NIST TN 1258 §4.1.1, figure 6).

The note's kinematic chain starts at the actuators: when joints are not directly driven, the joint
positions are computed from the actuator (motor) positions first. This module models the linear
transmissions of electric arms (gear trains, belts, coupled wrists) and the motor encoders.

Definition (the project's sign and order conventions, robot-parameters.md: "joint = motor / G"):

    θ = K θ_m,    K = C · diag(1/G)

with θ_m the motor angles [rad], G the gear ratios (motor turns per joint turn for an uncoupled joint;
a negative ratio reverses the direction) and C the (N, N) coupling matrix: C = I for independent
joints, a lower-triangular C when a motor drives its joint through the housings of the previous ones
(PUMA / Stäubli-style wrists, where joint 6 turns when motor 5 turns), a full block for a differential
wrist. Column j of C is how much each joint turns per turn of motor j's gear output.

Velocities and accelerations map with the same K. Torques follow from power conservation
(τᵀ θ̇ = τ_mᵀ θ̇_m for a lossless transmission): τ = K⁻ᵀ τ_m and τ_m = Kᵀ τ.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from nasrem.errors import ConfigError
from nasrem.wm.representations import FloatArray

__all__ = ["ActuatorTransmission"]

IntArray = npt.NDArray[np.int64]

_MAX_COUPLING_CONDITION = 1e8
_TWO_PI = 2.0 * math.pi


def _read_only(a: FloatArray) -> FloatArray:
    a.flags.writeable = False
    return a


class ActuatorTransmission:
    """A linear transmission between N motors and N joints: θ = K θ_m with K = C · diag(1/G).

    Args:
        gear_ratios: (N,) ratios G (nonzero, finite); joint = motor / G for an uncoupled joint.
        coupling: (N, N) coupling matrix C, invertible; ``None`` for the identity.

    Raises:
        ConfigError: ``gear_ratios`` empty, non-finite or containing 0; ``coupling`` of the wrong shape,
            non-finite or singular (condition number above 1e8).

    All maps accept an ``out=`` array of shape (N,). Positions are in [rad] (or [m] for a prismatic
    joint driven through a lead screw, with G in [rad/m]); torques in [N m] (or [N]). The encoder helpers
    use an internal scratch buffer: one object per thread.
    """

    def __init__(self, gear_ratios: npt.ArrayLike, coupling: npt.ArrayLike | None = None) -> None:
        G = np.array(gear_ratios, dtype=np.float64)
        if G.ndim != 1 or G.size == 0:
            raise ConfigError("gear_ratios", f"expected a non-empty 1-D array, got shape {G.shape}")
        if not np.all(np.isfinite(G)) or np.any(G == 0.0):
            raise ConfigError("gear_ratios", f"every ratio must be finite and nonzero, got {G.tolist()}")
        n = G.size
        if coupling is None:
            C = np.eye(n)
        else:
            C = np.array(coupling, dtype=np.float64)
            if C.shape != (n, n):
                raise ConfigError("coupling", f"expected shape ({n}, {n}) for {n} gear ratios, got {C.shape}")
            if not np.all(np.isfinite(C)):
                raise ConfigError("coupling", "contains a non-finite value")
            cond = np.linalg.cond(C)
            if not cond < _MAX_COUPLING_CONDITION:
                raise ConfigError(
                    "coupling", f"is singular or nearly so (condition number {cond:.3g}); it must be invertible"
                )
        K = C / G[np.newaxis, :]  # C · diag(1/G): column j scaled by 1/G_j
        K_inv = np.linalg.inv(K)
        self._G = _read_only(G)
        self._C = _read_only(C)
        self._K = _read_only(np.ascontiguousarray(K))
        self._K_inv = _read_only(np.ascontiguousarray(K_inv))
        self._K_T = _read_only(np.ascontiguousarray(K.T))
        self._K_inv_T = _read_only(np.ascontiguousarray(K_inv.T))
        self._scratch = np.empty(n)

    # -- properties ------------------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of motors (= joints)."""
        return int(self._G.size)

    @property
    def gear_ratios(self) -> FloatArray:
        """(N,) gear ratios G, read-only."""
        return self._G

    @property
    def coupling(self) -> FloatArray:
        """(N, N) coupling matrix C, read-only."""
        return self._C

    @property
    def matrix(self) -> FloatArray:
        """(N, N) K = C · diag(1/G), θ = K θ_m, read-only."""
        return self._K

    @property
    def inverse_matrix(self) -> FloatArray:
        """(N, N) K⁻¹ = diag(G) · C⁻¹, θ_m = K⁻¹ θ, read-only."""
        return self._K_inv

    # -- positions, velocities, torques ---------------------------------------------------------------

    def motor_to_joint_position(self, theta_m: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Joint positions θ = K θ_m from motor angles θ_m [rad]."""
        return np.matmul(self._K, theta_m, out=out)

    def joint_to_motor_position(self, theta: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Motor angles θ_m = K⁻¹ θ [rad] from joint positions θ."""
        return np.matmul(self._K_inv, theta, out=out)

    def motor_to_joint_velocity(self, dtheta_m: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Joint velocities θ̇ = K θ̇_m from motor velocities [rad/s] (also valid for accelerations)."""
        return np.matmul(self._K, dtheta_m, out=out)

    def joint_to_motor_velocity(self, dtheta: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Motor velocities θ̇_m = K⁻¹ θ̇ [rad/s] from joint velocities (also valid for accelerations)."""
        return np.matmul(self._K_inv, dtheta, out=out)

    def motor_to_joint_torque(self, tau_m: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Joint torques τ = K⁻ᵀ τ_m from motor torques τ_m [N m] (lossless: τᵀ θ̇ = τ_mᵀ θ̇_m)."""
        return np.matmul(self._K_inv_T, tau_m, out=out)

    def joint_to_motor_torque(self, tau: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
        """Motor torques τ_m = Kᵀ τ [N m] that produce the joint torques τ (lossless)."""
        return np.matmul(self._K_T, tau, out=out)

    # -- encoders -------------------------------------------------------------------------------------

    def counts_to_joint(
        self, counts: npt.ArrayLike, counts_per_rev_motor: npt.ArrayLike, out: FloatArray | None = None
    ) -> FloatArray:
        """Joint positions from motor encoder counts: θ = K (2π counts / cpr).

        ``counts_per_rev_motor``: counts per motor revolution (after quadrature decoding), a scalar or (N,),
        positive (not checked). The zero count is the motor angle 0, i.e. the joint zero.
        """
        s = self._scratch
        np.multiply(counts, _TWO_PI, out=s)
        np.divide(s, counts_per_rev_motor, out=s)
        return np.dot(self._K, s, out=out)

    def joint_to_counts(
        self, theta: npt.ArrayLike, counts_per_rev_motor: npt.ArrayLike, out: IntArray | None = None
    ) -> IntArray:
        """Integer motor encoder counts of joint positions θ: round(cpr K⁻¹ θ / 2π) (half to even).

        This is what a simulated encoder reports: the motor angle is quantised to the nearest count, so
        ``joint_to_motor_position(θ) - 2π counts / cpr`` lies within half a count (π / cpr) per motor and
        the joint-side error is K times that. ``out`` must be an int64 array of shape (N,).
        """
        s = self._scratch
        np.matmul(self._K_inv, theta, out=s)
        np.multiply(s, counts_per_rev_motor, out=s)
        np.divide(s, _TWO_PI, out=s)
        np.rint(s, out=s)
        if out is None:
            return s.astype(np.int64)
        np.copyto(out, s, casting="unsafe")
        return out
