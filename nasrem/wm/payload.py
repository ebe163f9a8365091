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

From measured data (SP's θ̇ differenced for θ̈), :class:`PayloadRegressorFilter` forms Y_N and y for every
servo sample and low-pass filters both alike, so the noise of the differenced θ̇ leaves the fit without
breaking the equation; :meth:`PayloadEstimator.update_regressor` takes the filtered pair. Fed exact θ̈
instead, :meth:`PayloadEstimator.update` needs no filter.

What a motion makes observable: the mass and the first moments across the direction of gravity show in
the gravity torques; a first moment along gravity does not (its weight has no lever arm), only in the
inertial torques of the motion's accelerations, typically ten times smaller than g. A tool kept vertical
(``configs/panda_redundant.yaml``: the tool points down the whole path) so gives c_x, c_y to a fraction
of a millimetre and c_z, along the tool, only to a few millimetres under the sensor noise.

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

from nasrem.wm.dynamics import FrictionModel, check_joint_vector, matrix

if TYPE_CHECKING:
    from nasrem.wm.robot import Robot

N_INERTIAL = 10  # Pinocchio's dynamic parameters per body
MAX_POINT_MASS_COM_M = 1.0  # [m] bound on |c| for the point-mass inertia: a tool load within 1 m of the last joint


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
        pin.rnea(self.model, self.data, q, qd, qdd)
        np.subtract(tau, self.data.tau, out=self._y)
        if self.include_friction:
            self._y += self._friction_model.compute(qd, self._friction)
        Y = matrix(pin.computeJointTorqueRegressor(self.model, self.data, q, qd, qdd), n)
        self._step(Y[:, self._cols], self._y)

    def update_regressor(self, Y_payload: np.ndarray, y: np.ndarray) -> None:
        """One RLS step from a given payload regressor Y_N (N, 10) and the unexplained torque y (N,) [N m].

        For data prepared outside :meth:`update`, e.g. both sides of y = Y_N Δπ low-pass filtered in
        parallel by :class:`PayloadRegressorFilter` (the equation is linear in Δπ, so filtering keeps it).
        """
        n = self.dof
        Y_payload = np.asarray(Y_payload, dtype=float)
        if Y_payload.shape != (n, N_INERTIAL):
            raise ValueError(f"Y_payload: expected shape ({n}, {N_INERTIAL}), got {Y_payload.shape}")
        y = check_joint_vector("y", y, n)
        if not (np.all(np.isfinite(Y_payload)) and np.all(np.isfinite(y))):
            raise ValueError("payload update: Y_payload and y must be finite")
        self._y[:] = y
        self._step(Y_payload, self._y)

    def _step(self, Y_payload: np.ndarray, y: np.ndarray) -> None:
        """The RLS step proper; ``y`` (this object's ``_y``) is modified in place."""
        n = self.dof
        np.copyto(self._Yfull, Y_payload)
        if self.estimate_inertia:
            np.copyto(self._Y, self._Yfull)
        else:
            np.copyto(self._Y, self._Yfull[:, :4])
            y -= self._Yfull[:, 4:] @ self._point_mass_inertia()
        # RLS: K = P Yᵀ (λ I + Y P Yᵀ)⁻¹, θ += K (y - Y θ), P = (P - K Y P) / λ.
        lam = self.forgetting
        np.matmul(self.P, self._Y.T, out=self._PYt)
        np.matmul(self._Y, self._PYt, out=self._S)
        self._S[np.diag_indices(n)] += lam
        self._K[:] = np.linalg.solve(self._S, self._PYt.T).T
        np.subtract(y, self._Y @ self.theta, out=self.residual)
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
        if m < 1e-6:
            return np.zeros(6)  # no (or a negative) mass yet: no inertia to remove
        # c = h / m, bounded: early in a fit, or under noise, m can be near 0 while h is not, and the
        # inertia m |c|² = |h|² / m would then grow without bound and feed back into y (the fit diverges).
        c = h / m
        norm = math.sqrt(float(c @ c))
        if norm > MAX_POINT_MASS_COM_M:
            c *= MAX_POINT_MASS_COM_M / norm
        I = m * (c @ c * np.eye(3) - np.outer(c, c))  # a point mass m at c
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


class PayloadRegressorFilter:
    """The payload's regressor Y_N and unexplained torque y of every servo sample, low-pass filtered in parallel.

    Sample k of a servo-rate history: θ_k [rad] and θ̇_k [rad/s] (SP's) and τ_k [N m], the torque applied
    from t_k to t_k + Δt (the executor's τ_act of sample k, which the arm holds for one period). With
    θ̈_k = (θ̇_{k+1} - θ̇_k) / Δt, the mean acceleration over that period, sample k gives

        y_k = τ_k - τ_nominal(θ_k, θ̇_k, θ̈_k) = Y_N(θ_k, θ̇_k, θ̈_k) Δπ        (module docstring)

    once sample k+1 has arrived. Differencing the measured velocity multiplies its noise by √2 / Δt
    (0.002 rad/s: 2.8 rad/s² at 1 kHz); that noise enters both Y_N (the payload's own inertial terms) and
    y (through -A θ̈ of the nominal model), errors in the variables whose bias grows with the noise's
    variance. A per-sample fit of raw differences is so biased that its mass comes out negative, and
    means over a 12 ms window still leave the first moments m c several times their size. Instead every
    column of Y_N and y itself pass through the same causal Butterworth low-pass H ("parallel filtering",
    Gautier & Khalil; Khalil & Dombre, *Modeling, identification and control of robots*, 2002, §12.5):
    Y_N and y are linear in θ̈, so H[y] = H[Y_N] Δπ holds exactly for a constant Δπ whatever lag H has,
    and the noise above the cutoff leaves both sides. After a :meth:`reset` the filter starts from zero
    (as if the past samples had all been Y_N = 0, y = 0, which satisfy the equation too), so every
    filtered pair is usable: the first ones are only smaller and noisier, and RLS weighs them so.

    The filtered pair changes no faster than the cutoff, so it is decimated: :meth:`add` takes a block of
    consecutive samples (one dynamics period's) and leaves the newest filtered pair in ``Y`` (N, 10) and
    ``y`` (N,) for one RLS step per block. A break in the history (a lost or skipped sample, a sample the
    executor did not run its control law on) calls for :meth:`reset`: differences across it mean nothing.
    """

    def __init__(
        self,
        robot: Robot,
        dt_s: float,
        cutoff_hz: float,
        order: int = 2,
        include_friction: bool = True,
        max_block: int = 256,
    ) -> None:
        from scipy.signal import butter

        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
        if not 0.0 < cutoff_hz < 0.5 / dt_s:
            raise ValueError(f"cutoff_hz must be in (0, {0.5 / dt_s:g}) (the sample rate's Nyquist), got {cutoff_hz}")
        if order < 1:
            raise ValueError(f"order must be >= 1, got {order}")
        self.model = robot.model
        self.data = robot.model.createData()
        self.dof = n = robot.dof
        self.dt_s = float(dt_s)
        self.cutoff_hz = float(cutoff_hz)
        self.b, self.a = butter(order, cutoff_hz, fs=1.0 / dt_s)
        self._zi = np.zeros((order, n * (N_INERTIAL + 1)))
        self._cols = slice(N_INERTIAL * (n - 1), N_INERTIAL * (n - 1) + N_INERTIAL)
        # Nominal inertial parameters of every body: τ_nominal = Y(θ, θ̇, θ̈) π_nominal + armature θ̈ (RNEA).
        self._pi_nominal = np.concatenate([self.model.inertias[j].toDynamicParameters() for j in range(1, n + 1)])
        self._armature = np.array(self.model.armature, dtype=float)
        self._viscous = np.asarray(robot.viscous, dtype=float)
        self._coulomb_pos = np.asarray(robot.coulomb_pos, dtype=float)
        self._coulomb_neg = np.asarray(robot.coulomb_neg, dtype=float)
        self.include_friction = include_friction and bool(
            np.any(self._viscous) or np.any(self._coulomb_pos) or np.any(self._coulomb_neg)
        )
        self.max_block = int(max_block)
        # One row per sample: (N, 11) = Y_N's 10 columns and y, filtered as one (N * 11) signal.
        self._raw = np.zeros((self.max_block, n, N_INERTIAL + 1))
        self._Y_all = np.zeros((self.max_block, n, N_INERTIAL * n))  # every body's columns, per sample
        # Work rows (θ, θ̇, τ): row 0 the pending sample, waiting for its successor's θ̇; then a block.
        self._samples = np.zeros((self.max_block + 1, 3, n))
        self._qdd = np.zeros((self.max_block, n))
        self._has_prev = False
        self._started = False
        self.Y = np.zeros((n, N_INERTIAL))
        self.y = np.zeros(n)
        self.samples = 0  # filtered samples since the last reset

    def reset(self) -> None:
        """Drop the pending sample and restart the filter at rest on the next one."""
        self._has_prev = False
        self._started = False
        self.samples = 0

    def add(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> int:
        """Append consecutive samples θ (M, N) [rad], θ̇ (M, N) [rad/s], τ (M, N) [N m]; return how many new
        samples were filtered (their newest in ``Y``, ``y``; 0: nothing new, the pair is unchanged)."""
        n = self.dof
        q, qd, tau = np.asarray(q), np.asarray(qd), np.asarray(tau)
        if q.ndim != 2 or q.shape[1] != n or qd.shape != q.shape or tau.shape != q.shape:
            raise ValueError(f"q, qd and tau: expected equal shapes (M, {n}), got {q.shape}, {qd.shape}, {tau.shape}")
        done = 0
        for start in range(0, len(q), self.max_block):
            done += self._add_block(
                q[start : start + self.max_block],
                qd[start : start + self.max_block],
                tau[start : start + self.max_block],
            )
        return done

    def _add_block(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> int:
        """:meth:`add` for at most ``max_block`` samples: row 0 of the work buffer is the pending sample."""
        m = len(q)
        if m == 0:
            return 0
        s = self._samples
        s[1 : m + 1, 0] = q
        s[1 : m + 1, 1] = qd
        s[1 : m + 1, 2] = tau
        if not np.isfinite(s[1 : m + 1]).all():
            raise ValueError("payload regressor: q, qd and tau must be finite")
        rows = s[0 if self._has_prev else 1 : m + 1]  # without a pending sample, the block's first one waits
        k = len(rows) - 1
        if k > 0:
            qdd = self._qdd[:k]
            np.subtract(rows[1:, 1], rows[:-1, 1], out=qdd)
            qdd /= self.dt_s
            self._filter(rows[:-1, 0], rows[:-1, 1], qdd, rows[:-1, 2])
        s[0] = s[m]  # the newest sample is the next block's pending one
        self._has_prev = True
        return k

    def _filter(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray) -> None:
        from scipy.signal import lfilter

        m, model, data = len(qdd), self.model, self.data
        Y_all = self._Y_all[:m]
        for i in range(m):
            Y_all[i] = matrix(pin.computeJointTorqueRegressor(model, data, q[i], qd[i], qdd[i]), self.dof)
        raw = self._raw[:m]
        raw[:, :, :N_INERTIAL] = Y_all[:, :, self._cols]
        # One regressor gives both Y_N and τ_nominal = Y π_nominal + armature θ̈ (as RNEA): y = τ - τ_nominal.
        y = raw[:, :, N_INERTIAL]
        np.matmul(Y_all, self._pi_nominal, out=y)
        y += self._armature * qdd
        np.subtract(tau, y, out=y)
        if self.include_friction:
            # y += friction(θ̇) = -(B G² θ̇ + c(θ̇)), as τ_act = RNEA - friction (nasrem.wm.robot.Robot.friction)
            coulomb = np.where(qd > 0, self._coulomb_pos, np.where(qd < 0, self._coulomb_neg, 0.0))
            y -= self._viscous * qd + coulomb
        flat = raw.reshape(m, -1)
        if not self._started:
            self._zi[:] = 0.0
            self._started = True
        out, self._zi = lfilter(self.b, self.a, flat, axis=0, zi=self._zi)
        last = out[-1].reshape(self.dof, N_INERTIAL + 1)
        self.Y[:] = last[:, :N_INERTIAL]
        self.y[:] = last[:, N_INERTIAL]
        self.samples += m


class PayloadAdaptation:
    """Adaptive control's other half (§2.4.3): the estimated payload folded into the models the dynamics
    terms come from, so A, b, g, τ_model and the operational-space terms carry it.

    The payload is a point mass m at c (the last joint's frame) added to the last body of each attached
    model (``attach``: a model the support computes with, never the estimator's own, which must stay
    nominal for y = τ_act − τ_nominal to remain the payload's). The estimator's confidence gates it: an
    estimate is taken only after ``min_updates`` updates and while its mass standard deviation is at most
    ``max_mass_std_kg``, a negative mass is taken as none; otherwise the payload taken last stays.
    """

    def __init__(self, min_updates: int, max_mass_std_kg: float) -> None:
        self.min_updates = int(min_updates)
        self.max_mass_std_kg = float(max_mass_std_kg)
        self._models: list[tuple[pin.Model, pin.Inertia]] = []
        #: The payload in the models: mass [kg] and centre of mass in the last joint's frame [m].
        self.mass_kg = 0.0
        self.com_joint = np.zeros(3)

    def attach(self, model: pin.Model) -> None:
        """A model to carry the payload (its last body's nominal inertia kept); the payload taken so far
        goes into it at once."""
        j = model.njoints - 1
        self._models.append((model, pin.Inertia(model.inertias[j])))
        self._apply(model, self._models[-1][1])

    def detach(self, model: pin.Model) -> None:
        self._models = [(m, nominal) for m, nominal in self._models if m is not model]

    def offer(self, estimator: PayloadEstimator) -> bool:
        """Take the estimator's payload if it is confident (class docstring); True when the models changed."""
        if estimator.samples < self.min_updates or estimator.mass_std_kg > self.max_mass_std_kg:
            return False
        m = max(estimator.mass_kg, 0.0)
        c = estimator.first_moment_joint / m if m > 0.0 else np.zeros(3)
        if np.linalg.norm(c) > MAX_POINT_MASS_COM_M:
            return False
        self.mass_kg, self.com_joint = m, c
        for model, nominal in self._models:
            self._apply(model, nominal)
        return True

    def _apply(self, model: pin.Model, nominal: pin.Inertia) -> None:
        payload = pin.Inertia(self.mass_kg, self.com_joint, np.zeros((3, 3)))
        model.inertias[model.njoints - 1] = nominal + payload
