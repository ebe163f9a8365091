"""The Servo Task Decomposition executor (§2.4.3, §4.3): the control law, the safe hold, torque limits.

:class:`ServoExecutor` turns the planned set point and the world model's terms into the actuator
torque τ_act, for one of the servo algorithms

- ``pd``: τ = Kp e + Kv ė (model-free; torque-unit gains ``td.gains.pd_kp``, ``pd_kv``),
- ``pd_gravity``: the same plus g(θ),
- ``computed_torque``: τ = A [Kp e + Kv ė + θ̈_d] + C θ̇ + g - friction(θ̇) with A, C, g and the friction
  model from the dynamics support (refreshed every ``wm.dynamics.period_s``); C θ̇ uses this cycle's θ̇,
- ``feedforward``: τ = τ_model(θ_d, θ̇_d, θ̈_d) + Kp e + Kv ė (fig. 8), τ_model from the dynamics support,
- ``operational_space``: τ = Jᵀ (Λ (ẍ_d + Kp e_x + Kv ė_x) + μ + p) + Nᵀ τ_posture with J at the servo rate
  and Λ, μ, p, J̄ from the dynamics support; the posture torque keeps redundant arms near ``td.posture``,
- ``hybrid_force``: hybrid position/force control in Khatib's unified operational-space form (Khatib 1987,
  "A unified approach for motion and force control of robot manipulators: the operational space
  formulation", IEEE J. Robotics and Automation 3(1)): with Ω̄ = n nᵀ the force-controlled direction n of
  C_z and Ω = I - Ω̄, F = Λ (Ω (ẍ_d + Kp e_x + Kv ė_x) - Ω̄ kv_f ẋ) + Ω̄ (f_d + kf (f_d - f) + ki ∫(f_d - f))
  + μ + p, τ = Jᵀ F + Nᵀ τ_posture; without a force-controlled direction it is ``operational_space``. Λ Ω
  keeps the coupling Λ_nt a_t along n: with the tool held along n by the surface it cancels what the
  tangential acceleration would push into it (projecting it away, Ω Λ Ω, doubled the force errors of the
  slide). (Why
  this form and not Raibert and Craig's 1981 selection in joint space: the motion directions stay
  decoupled through Λ, and An and Hollerbach 1987 showed the joint-space form unstable in some
  configurations of an arm; and it reuses the operational-space terms the dynamics support already makes.)
- ``resolved_rate``: θ̇_cmd = J_inv (ẋ_d + Kp_x e_x) with the kinematics support's damped inverse, θ_cmd
  integrated, tracked with a joint PD + gravity,

plus τ_avd from the avoidance support when obstacles are configured. When its inputs are stale or SP
reports a comparator fault it switches to a **safe hold**: τ = g(θ) - Kv_hold θ̇ with the newest g, and
says why (``hold_reason``); after a lost or missing contact (``POSITION_HOLDS``) ``hybrid_force`` holds the
pose instead, in position control. Every command is clipped to the actuator torque limits; demands beyond them
are counted.

No process code: :mod:`nasrem.td.td_node` feeds it from the global data system.
"""

from __future__ import annotations

import numpy as np

from nasrem.config.sections import GainsConfig
from nasrem.interfaces.vocabulary import ALGORITHM_IDS, CARTESIAN_ALGORITHMS, POSITION_HOLDS, HoldReason, Mode
from nasrem.td.kernels import computed_torque_demand, limit_demand
from nasrem.wm.control import (
    cartesian_computed_torque,
    computed_torque,
    feedforward_torque,
    pd_gravity_torque,
    pd_torque,
    pose_error,
    posture_torque,
)


class ServoInputs:
    """The executor's inputs, preallocated; the TD node copies records into them each cycle."""

    def __init__(self, dof: int) -> None:
        n = dof
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self.q_d = np.zeros(n)
        self.qd_d = np.zeros(n)
        self.qdd_d = np.zeros(n)
        self.T = np.eye(4)  # tool pose in C_z
        self.J = np.zeros((6, n))
        self.J_inv = np.zeros((n, 6))
        self.T_d = np.eye(4)
        self.xd_d = np.zeros(6)
        self.xdd_d = np.zeros(6)
        self.A = np.eye(n)
        self.C = np.zeros((n, n))
        self.g = np.zeros(n)
        self.friction = np.zeros(n)
        self.tau_model = np.zeros(n)
        self.Lambda = np.eye(6)
        self.mu = np.zeros(6)
        self.p = np.zeros(6)
        self.N_T = np.zeros((n, n))
        self.N_kin = np.zeros((n, n))  # null-space projector of the kinematics support's inverse
        self.tau_avd = np.zeros(n)
        # Force control (hybrid_force): the tool's measured wrench on the environment and its set point in
        # C_z axes [N, N m], the force-controlled direction (unit, C_z axes) and whether it is in force now.
        self.wrench = np.zeros(6)
        self.f_d = np.zeros(6)
        self.force_direction = np.array([0.0, 0.0, -1.0])
        self.force_controlled = False


class ServoExecutor:
    """The control law of one servo algorithm, with safe hold and torque limiting (module docstring)."""

    def __init__(
        self,
        dof: int,
        algorithm: str,
        gains: GainsConfig,
        torque_limits: np.ndarray,
        hold_kv: np.ndarray,
        posture: np.ndarray,
        period_s: float,
        blend_s: float = 0.0,
    ) -> None:
        self.dof = dof
        self.period_s = period_s
        # Bumpless transfer: at a switch of algorithm or mode, the step between the last torque and the
        # new law's first one fades out linearly over blend_s, so the torque is continuous.
        self.blend_cycles = max(0, round(blend_s / period_s))
        self._blend_offset = np.zeros(dof)
        self._blend_left = 0
        self._last_demand = np.zeros(dof)
        self._last_key = (-1, -1)
        self._have_last = False
        self.torque_limits = np.asarray(torque_limits, dtype=float)
        self.hold_kv = np.asarray(hold_kv, dtype=float)
        self.posture = np.asarray(posture, dtype=float).copy()
        self.tau = np.zeros(dof)
        self.tau_demand = np.zeros(dof)
        self.e = np.zeros(dof)
        self.ed = np.zeros(dof)
        self.e_x = np.zeros(6)
        self.ed_x = np.zeros(6)
        self.xd = np.zeros(6)
        self.q_cmd = np.zeros(dof)
        self.qd_cmd = np.zeros(dof)
        self._tau_posture = np.zeros(dof)
        self._a_x = np.zeros(6)
        self._F = np.zeros(6)
        self._n6 = np.zeros(6)
        self._tmp6 = np.zeros(6)
        #: The force error's integral along the force direction [N] (hybrid_force), reset whenever the
        #: direction enters force control from position control (not after a hold, which keeps it).
        self.f_integral_n = 0.0
        self._was_force = False
        self._b = np.zeros(dof)
        self._tmp = np.zeros(dof)
        self._tmp2 = np.zeros(dof)
        # The control laws' scratch (nasrem.wm.control), so that no law allocates in the cycle.
        self._work = (np.zeros(dof), np.zeros(dof))
        self._posture_work = (np.zeros(dof), np.zeros(dof), np.zeros(dof), np.zeros(dof))
        self._cartesian_work = (np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(dof))
        self._neg_limits = -self.torque_limits
        self.mode = Mode.STARTING
        self.hold_reason = HoldReason.NO_DATA
        self.saturation_cycles = 0
        self.q_cmd_initialised = False
        self.set_algorithm(algorithm, gains)

    def set_algorithm(self, algorithm: str, gains: GainsConfig) -> None:
        if algorithm not in ALGORITHM_IDS:
            raise ValueError(f"unknown servo algorithm {algorithm!r}; one of {', '.join(ALGORITHM_IDS)}")
        self.algorithm = algorithm
        self.algorithm_id = ALGORITHM_IDS[algorithm]
        assert gains.pd_kp is not None and gains.pd_kv is not None, "gains from nasrem.td.torque_gains.torque_gains"
        self.kp = np.asarray(gains.kp, dtype=float)
        self.kv = np.asarray(gains.kv, dtype=float)
        self.kp_x = np.asarray(gains.kp_cartesian, dtype=float)
        self.kv_x = np.asarray(gains.kv_cartesian, dtype=float)
        self.k_posture = float(gains.k_posture)
        self.kv_posture = 2.0 * np.sqrt(self.k_posture)
        self.k_posture_rate = float(gains.k_posture_rate)
        self.pd_kp = np.asarray(gains.pd_kp, dtype=float)
        self.pd_kv = np.asarray(gains.pd_kv, dtype=float)
        # The compiled computed torque takes diagonal gains, one per joint (scalars and matrices: numpy).
        self._diagonal_gains = self.kp.shape == (self.dof,) and self.kv.shape == (self.dof,)
        self.kf_force = float(gains.kf_force)
        self.ki_force = float(gains.ki_force)
        self.kv_force = float(gains.kv_force)
        self.q_cmd_initialised = False

    @property
    def cartesian(self) -> bool:
        return self.algorithm in CARTESIAN_ALGORITHMS

    def compute(self, x: ServoInputs, hold_reason: HoldReason) -> np.ndarray:
        """τ_act [N m] for this cycle (also in ``self.tau``); holds when ``hold_reason`` is not NONE."""
        if hold_reason in POSITION_HOLDS and self.algorithm == "hybrid_force":
            # the tool lost (or found no) surface: hold the pose the force task latched, in position control
            self.mode = Mode.HOLD
            self.hold_reason = hold_reason
            x.force_controlled = False
            self._hybrid_force(x, self.tau_demand)
        elif hold_reason != HoldReason.NONE:
            self.mode = Mode.HOLD
            self.hold_reason = hold_reason
            np.multiply(self.hold_kv, x.qd, out=self.tau_demand)
            np.subtract(x.g, self.tau_demand, out=self.tau_demand)
            self.q_cmd_initialised = False
            # (the force error's integral is kept: after a short hold the force law goes on where it was)
        else:
            self.mode = Mode.RUNNING
            self.hold_reason = HoldReason.NONE
            self._control(x)
        # The tail, one compiled call (nasrem.td.kernels.limit_demand): τ_avd, the bumpless blend, the
        # saturation count and the clip to [-lim, lim].
        key = (self.algorithm_id, self.mode + 8 * x.force_controlled)  # (a switch into force control blends too)
        start_blend = bool(self._have_last and key != self._last_key and self.blend_cycles)
        if start_blend:
            self._blend_left = self.blend_cycles
        self._last_key = key
        blend_factor = 0.0
        if self._blend_left > 0:
            blend_factor = self._blend_left / self.blend_cycles
            self._blend_left -= 1
        if limit_demand(
            self.tau_demand,
            x.tau_avd,
            self._last_demand,
            self._blend_offset,
            start_blend,
            blend_factor,
            self.torque_limits,
            self._neg_limits,
            self.tau,
        ):
            self.saturation_cycles += 1
        self._have_last = True
        return self.tau

    def _control(self, x: ServoInputs) -> None:
        alg, out = self.algorithm, self.tau_demand
        if alg != "computed_torque" or not self._diagonal_gains:  # (else the kernel makes e and ė)
            np.subtract(x.q_d, x.q, out=self.e)
            np.subtract(x.qd_d, x.qd, out=self.ed)
        if alg == "pd":
            pd_torque(self.e, self.ed, self.pd_kp, self.pd_kv, out=out)
        elif alg == "pd_gravity":
            pd_gravity_torque(self.e, self.ed, x.g, self.pd_kp, self.pd_kv, out=out)
        elif alg == "computed_torque" and self._diagonal_gains:  # one compiled call (nasrem.td.kernels)
            computed_torque_demand(
                x.q_d, x.q, x.qd_d, x.qd, x.qdd_d, x.A, x.C, x.g, x.friction, self.kp, self.kv,
                self.e, self.ed, self._b, self._work[0], out,
            )  # fmt: skip
        elif alg == "computed_torque":
            np.dot(x.C, x.qd, out=self._b)
            computed_torque(
                x.A, self._b, x.g, self.e, self.ed, x.qdd_d, self.kp, self.kv, x.friction, out=out, work=self._work
            )
        elif alg == "feedforward":
            feedforward_torque(x.tau_model, self.e, self.ed, self.pd_kp, self.pd_kv, out=out)
        elif alg == "operational_space":
            pose_error(x.T, x.T_d, out=self.e_x)
            np.matmul(x.J, x.qd, out=self.xd)
            np.subtract(x.xd_d, self.xd, out=self.ed_x)
            posture_torque(
                x.q, x.qd, self.posture, self.k_posture, self.kv_posture, x.A, self._tau_posture, self._posture_work
            )
            cartesian_computed_torque(
                x.J,
                x.Lambda,
                x.mu,
                x.p,
                x.xdd_d,
                self.e_x,
                self.ed_x,
                self.kp_x,
                self.kv_x,
                x.N_T,
                self._tau_posture,
                out=out,
                work=self._cartesian_work,
            )
            out -= x.friction
        elif alg == "hybrid_force":
            self._hybrid_force(x, out)
        elif alg == "resolved_rate":
            if not self.q_cmd_initialised:
                self.q_cmd[:] = x.q
                self.q_cmd_initialised = True
            pose_error(x.T, x.T_d, out=self.e_x)
            np.multiply(self.kp_x, self.e_x, out=self.ed_x)
            self.ed_x += x.xd_d
            np.matmul(x.J_inv, self.ed_x, out=self.qd_cmd)
            if self.k_posture_rate > 0.0:
                # Redundancy resolution: joint rates toward the posture, in the task's null space.
                np.subtract(self.posture, x.q, out=self._tmp)
                self._tmp *= self.k_posture_rate
                self.qd_cmd += np.matmul(x.N_kin, self._tmp, out=self._tmp2)
            self.q_cmd += np.multiply(self.qd_cmd, self.period_s, out=self._tmp)
            np.subtract(self.q_cmd, x.q, out=self.e)
            np.subtract(self.qd_cmd, x.qd, out=self.ed)
            pd_gravity_torque(self.e, self.ed, x.g, self.pd_kp, self.pd_kv, out=out)
        else:  # pragma: no cover - guarded by set_algorithm
            raise ValueError(alg)
        if not (alg == "hybrid_force" and x.force_controlled):
            self._was_force = False

    def _hybrid_force(self, x: ServoInputs, out: np.ndarray) -> None:
        """The hybrid position/force law of the module docstring into ``out`` [N m], without allocating:
        Ω̄ v = n (n·v) for the one force direction n (the translation rows), so the projections are dot
        products and the force loop's integral is the scalar ∫ n·(f_d - f)."""
        pose_error(x.T, x.T_d, out=self.e_x)
        np.matmul(x.J, x.qd, out=self.xd)
        np.subtract(x.xd_d, self.xd, out=self.ed_x)
        a, F, tmp = self._a_x, self._F, self._tmp6
        np.multiply(self.kp_x, self.e_x, out=a)
        np.multiply(self.kv_x, self.ed_x, out=tmp)
        a += tmp
        a += x.xdd_d
        if x.force_controlled:
            n6 = self._n6
            n6[:3] = x.force_direction
            # Ω a - Ω̄ kv_f ẋ: the motion acceleration off n, the active damping along it
            np.multiply(n6, float(n6 @ a) + self.kv_force * float(n6 @ self.xd), out=tmp)
            a -= tmp
            np.matmul(x.Lambda, a, out=F)
            if not self._was_force:
                self.f_integral_n = 0.0
                self._was_force = True
            f_d_n = float(n6 @ x.f_d)
            e_n = f_d_n - float(n6 @ x.wrench)
            self.f_integral_n += self.ki_force * self.period_s * e_n
            np.multiply(n6, f_d_n + self.kf_force * e_n + self.f_integral_n, out=tmp)
            F += tmp  # Ω̄ (f_d + kf e_f + ki ∫ e_f)
        else:
            np.matmul(x.Lambda, a, out=F)
        F += x.mu
        F += x.p
        np.matmul(x.J.T, F, out=out)
        posture_torque(
            x.q, x.qd, self.posture, self.k_posture, self.kv_posture, x.A, self._tau_posture, self._posture_work
        )
        np.matmul(x.N_T, self._tau_posture, out=self._tmp)
        out += self._tmp
        out -= x.friction
