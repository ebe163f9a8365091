"""The simulated arm: a MuJoCo model of the robot description standing in for the hardware.

:class:`SimulatedArm` is the plant and its sensors, without any process code (the node in
:mod:`nasrem.hw.arm_node` runs it on the global data system). Each :meth:`step`:

1. applies the commanded joint torques (zero-order hold over the step, clipped to the actuator
   limits: the motors saturate like real ones, and saturation is counted),
2. adds the asymmetric part of the Coulomb friction the MJCF cannot carry (see
   :func:`nasrem.description.mjcf.coulomb_split`),
3. integrates MuJoCo by one servo period.

:meth:`brake` is the drives' own stop when the commands stop (see :mod:`nasrem.hw.arm_node`): one
period of a damping-only torque computed from the plant's velocity.

:meth:`sense` then produces what hardware would report (§2.1, table 1): motor encoder counts
(quantised), joint velocities, joint torques and the wrist strain-gauge readings, with configurable
noise, sensor ids and a timestamp. The true state is kept alongside for evaluation only.

The plant can be perturbed on purpose (payload on the tool, friction scale) to create model mismatch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from nasrem.config.sections import PlantConfig, ServoConfig
from nasrem.description.environment import TOOL_TIP_GEOM, EnvironmentObject
from nasrem.description.mjcf import (
    WRIST_FORCE_SENSOR,
    WRIST_SITE,
    WRIST_TORQUE_SENSOR,
    MjcfOptions,
    coulomb_split,
    load_plant,
)
from nasrem.description.robot_description import RobotDescription
from nasrem.hw.kernels import clip_command, sense_joints
from nasrem.hw.wrist_gauges import WristGauges
from nasrem.interfaces.vocabulary import N_GAUGES

# Sensor ids (§2.1): type and instance, "the sensor at the nth joint of the mth manipulator".
SENSOR_JOINT_POSITION = 1
SENSOR_JOINT_VELOCITY = 2
SENSOR_JOINT_TORQUE = 3
SENSOR_WRIST_GAUGE = 4


def sensor_id(kind: int, manipulator: int, instance: int) -> int:
    """A 32-bit sensor id: type (8 bits) | manipulator (8 bits) | instance (16 bits, 1-based joint)."""
    return (kind << 24) | (manipulator << 16) | instance


def decode_sensor_id(sid: int) -> tuple[int, int, int]:
    """(type, manipulator, instance) of a sensor id."""
    return (sid >> 24) & 0xFF, (sid >> 16) & 0xFF, sid & 0xFFFF


@dataclass(frozen=True)
class PlantOptions:
    """Plant perturbations and sensor models (see ``plant.*`` in the run config)."""

    timestep_s: float = 0.001
    payload_mass_kg: float = 0.0
    payload_com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction_scale: float = 1.0
    encoder_counts_per_rev: int | None = None  # None: the data sheet's (a different value perturbs the plant)
    velocity_noise_std: float = 0.0
    torque_noise_std: float = 0.0
    gauge_noise_std: float = 0.0
    seed: int = 1
    manipulator: int = 1
    coulomb_smoothing_rad_s: float = 1e-3
    brake_time_constant_s: float = 0.01
    environment: tuple[EnvironmentObject, ...] = ()
    tool_tip_radius_m: float = 0.01
    substeps: int = 1  # MuJoCo steps per servo period (the command held over them)

    @property
    def brake_tau_s(self) -> float:
        """The brake's time constant in use [s]: the configured one, at least two servo periods (the
        brake is applied explicitly over a period; its speed decay factor 1 - dt/T stays in [0.5, 1))."""
        return max(self.brake_time_constant_s, 2.0 * self.timestep_s)

    @classmethod
    def from_config(cls, servo: ServoConfig, p: PlantConfig) -> PlantOptions:
        """The plant of the ``plant`` section at the servo period."""
        return cls(
            timestep_s=servo.period_s,
            payload_mass_kg=p.payload_mass_kg,
            payload_com_m=(p.payload_com_m[0], p.payload_com_m[1], p.payload_com_m[2]),
            friction_scale=p.friction_scale,
            encoder_counts_per_rev=p.encoder_counts_per_rev,
            velocity_noise_std=p.velocity_noise_std,
            torque_noise_std=p.torque_noise_std,
            gauge_noise_std=p.gauge_noise_std,
            seed=p.seed,
            brake_time_constant_s=p.brake_time_constant_s,
            environment=p.environment,
            tool_tip_radius_m=p.tool_tip_radius_m,
            substeps=p.substeps,
        )


class SimulatedArm:
    """MuJoCo plant + sensors for one robot description (see the module docstring)."""

    def __init__(self, desc: RobotDescription, options: PlantOptions, q0: np.ndarray | None = None) -> None:
        self.desc = desc
        self.opt = options
        self.dof = desc.dof
        self.model = load_plant(
            desc,
            MjcfOptions(
                timestep_s=options.timestep_s / options.substeps,
                payload_mass_kg=options.payload_mass_kg,
                payload_com_m=options.payload_com_m,
                environment=options.environment,
                tool_tip_radius_m=options.tool_tip_radius_m,
            ),
        )
        self.model.dof_damping[:] *= options.friction_scale
        self.model.dof_frictionloss[:] *= options.friction_scale
        _, self.coulomb_bias = coulomb_split(desc)
        self.coulomb_bias = self.coulomb_bias * options.friction_scale
        self.data = mujoco.MjData(self.model)
        self.torque_limits = desc.torque_limits()
        self.wrist = WristGauges(desc.sensors.wrist)
        self.rng = np.random.default_rng(options.seed)
        self._adr_force = self.model.sensor_adr[
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, WRIST_FORCE_SENSOR)
        ]
        self._adr_torque = self.model.sensor_adr[
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, WRIST_TORQUE_SENSOR)
        ]
        # The tool body: the one that carries the wrist sensor's site (its name differs between a YAML
        # robot's plant and a URDF or MJCF robot's).
        site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, WRIST_SITE)
        self.tool_body = int(self.model.site_bodyid[site])
        # The tool tip's contacts with the environment (-1: no environment, nothing to touch).
        self.tip_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, TOOL_TIP_GEOM)
        #: The force the tool tip exerts on the environment [N], world frame, from MuJoCo's contact
        #: solution (mj_contactForce): the truth the force paths are measured against (evaluation only).
        self.contact_force = np.zeros(3)
        #: The deepest penetration of the tool tip into an object [m] (0: no contact).
        self.contact_depth_m = 0.0
        self.in_contact = False
        self._contact6 = np.zeros(6)
        self._force_now = np.zeros(3)
        self._depth_now = 0.0
        self._force_sum = np.zeros(3)
        self._depth_max = 0.0
        # Preallocated outputs.
        self.tau_applied = np.zeros(self.dof)
        self.counts = np.zeros(self.dof, dtype=np.int64)  # whole counts
        self.qd_meas = np.zeros(self.dof)
        self.tau_meas = np.zeros(self.dof)
        self.gauges = np.zeros(N_GAUGES)
        self.wrench_true = np.zeros(6)
        self.saturated = np.zeros(self.dof, dtype=bool)
        #: Whether any joint saturated in the last step (``saturated.any()``).
        self.any_saturated = False
        self.saturation_count = 0
        self.sensor_ids = np.array(
            [sensor_id(SENSOR_JOINT_POSITION, options.manipulator, i + 1) for i in range(self.dof)]
            + [sensor_id(SENSOR_JOINT_VELOCITY, options.manipulator, i + 1) for i in range(self.dof)]
            + [sensor_id(SENSOR_JOINT_TORQUE, options.manipulator, i + 1) for i in range(self.dof)]
            + [sensor_id(SENSOR_WRIST_GAUGE, options.manipulator, k + 1) for k in range(N_GAUGES)],
            dtype=np.uint32,
        )
        cpr = options.encoder_counts_per_rev
        self._cpr = float(cpr if cpr is not None else desc.sensors.encoders.counts_per_rev)
        gear = np.array([lk.motor.gear_ratio for lk in desc.links], dtype=float)
        self._counts_per_rad = gear * self._cpr / (2 * math.pi)
        # Coupled joints (fig. 6, the data sheet's C): the motors stand at θ_m = diag(G) C⁻¹ θ, the inverse
        # this plant's own; independent joints skip the product.
        coupling = desc.sensors.encoders.coupling
        self._joint_to_motor: np.ndarray | None = None if coupling is None else np.linalg.inv(np.array(coupling))
        self._q_motor_side = np.zeros(self.dof)
        self._noisy = options.velocity_noise_std > 0 or options.torque_noise_std > 0 or options.gauge_noise_std > 0
        self._noise_block = np.zeros((1024, 2 * self.dof + N_GAUGES))
        self._noise_i = len(self._noise_block)
        self._no_noise = np.zeros(0)
        self._gauge_noise_scaled = np.zeros(N_GAUGES)
        # Views of MjData made once (each attribute access builds a new array object).
        d = self.data
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._qfrc_applied, self._actuator_force = d.qfrc_applied, d.actuator_force
        self._force = d.sensordata[self._adr_force : self._adr_force + 3]
        self._torque = d.sensordata[self._adr_torque : self._adr_torque + 3]
        self._neg_limits = -self.torque_limits
        self._neg_bias = -self.coulomb_bias
        self._inv_smoothing = 1.0 / options.coulomb_smoothing_rad_s
        self._brake_gain = -1.0 / options.brake_tau_s
        self._brake_tau = np.zeros(self.dof)
        self._brake_ratio = np.zeros(self.dof)
        if q0 is not None:
            self.reset(q0)
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        """True joint positions [rad or m] (evaluation only)."""
        return self._qpos

    @property
    def qd(self) -> np.ndarray:
        """True joint velocities (evaluation only)."""
        return self._qvel

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def reset(self, q0: np.ndarray, qd0: np.ndarray | None = None) -> None:
        self.data.qpos[:] = q0
        self.data.qvel[:] = 0.0 if qd0 is None else qd0
        self.data.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def step(self, tau_cmd: np.ndarray) -> None:
        """Apply τ_cmd [N m] (clipped to the torque limits) for one period and integrate."""
        lim, applied = self.torque_limits, self.tau_applied
        # Clipping changed something (NaN != NaN: a NaN command counts as changed).
        if clip_command(tau_cmd, lim, self._neg_limits, applied):
            np.greater(np.abs(tau_cmd), lim, out=self.saturated)
            self.any_saturated = bool(self.saturated.any())
            if self.any_saturated:
                self.saturation_count += 1
            if not np.isfinite(applied).all():
                applied[:] = 0.0  # a real amplifier would trip; never integrate NaN
        elif self.any_saturated:
            self.saturated[:] = False
            self.any_saturated = False
        self._ctrl[:] = applied
        # Asymmetric Coulomb remainder: a constant torque -bias while moving, whichever the direction
        # (T_c(sign θ̇) = sym·sign θ̇ + bias), faded in through zero speed: -bias |tanh(θ̇ / smoothing)|.
        f = self._qfrc_applied
        np.multiply(self._qvel, self._inv_smoothing, out=f)
        np.tanh(f, out=f)
        np.abs(f, out=f)
        f *= self._neg_bias
        if self.tip_geom < 0:
            for _ in range(self.opt.substeps):
                mujoco.mj_step(self.model, self.data)
            return
        # With an environment: the contact force over the period is the mean over the substeps (the
        # impulse over the period divided by it), the penetration the deepest.
        self._force_sum[:] = 0.0
        self._depth_max = 0.0
        for _ in range(self.opt.substeps):
            mujoco.mj_step(self.model, self.data)
            self._contact_now()
            self._force_sum += self._force_now
            self._depth_max = max(self._depth_max, self._depth_now)
        self._force_sum *= 1.0 / self.opt.substeps

    def brake(self) -> None:
        """Brake for one period: apply τ = -s · M(q) θ̇ / T_b [N m] and integrate (see :meth:`step`).

        Damping only, as a drive's dynamic brake (shorted windings give a torque proportional to the
        speed and nothing else): no gravity compensation, no set point. The robot descriptions carry
        no holding brakes, so under gravity the arm settles to a slow sag of about T_b M⁻¹ g instead
        of stopping dead. The damping matrix M(q) / T_b (M: the plant's joint-space inertia at the
        configuration of the last step, armature included) slows every joint with the same time
        constant T_b whatever its inertia; a constant damping per joint derived from the torque limits
        would be unstable when applied explicitly over a period on light joints (the Panda's wrist:
        dt D / M ≈ 10 for full torque at 0.5 rad/s) and undefined where no limit is given.

        ``s`` ≤ 1 scales the whole vector into the torque limits: one factor keeps the direction of
        -M θ̇, so the brake only ever takes energy out (θ̇ᵀτ = -s θ̇ᵀ M θ̇ / T_b ≤ 0), where clipping
        each joint on its own could push some joint through the coupling.
        """
        tau, ratio = self._brake_tau, self._brake_ratio
        mujoco.mj_mulM(self.model, self.data, tau, self._qvel)
        tau *= self._brake_gain
        np.abs(tau, out=ratio)
        np.maximum(ratio, 1e-300, out=ratio)
        np.divide(self.torque_limits, ratio, out=ratio)
        s = float(ratio.min())
        if s < 1.0:
            tau *= s * (1.0 - 1e-12)  # strictly inside the limits: a brake is not a saturated command
        self.step(tau)

    def _next_noise(self) -> np.ndarray:
        """One sample's standard-normal noise for every noisy channel (drawn in blocks: one RNG call per
        thousand samples instead of three per sample; the sequence is still fixed by the seed)."""
        if self._noise_i >= len(self._noise_block):
            self.rng.standard_normal(out=self._noise_block)
            self._noise_i = 0
        row = self._noise_block[self._noise_i]
        self._noise_i += 1
        return row

    def sense(self) -> None:
        """Fill ``counts``, ``qd_meas``, ``tau_meas``, ``gauges`` (and ``wrench_true``) from the plant."""
        n = self.dof
        # Encoders: the motor angle quantised to whole counts, counts = round(G C⁻¹ θ cpr / 2π); the
        # velocity and torque readings, measured = true + std z; the wrist's true wrench: one call.
        q = self._qpos
        if self._joint_to_motor is not None:
            np.matmul(self._joint_to_motor, self._qpos, out=self._q_motor_side)
            q = self._q_motor_side
        noise = self._next_noise() if self._noisy else None
        o = self.opt
        sense_joints(
            q, self._counts_per_rad, self.counts, self._qvel, self._actuator_force,
            noise is not None, self._no_noise if noise is None else noise,
            o.velocity_noise_std, o.torque_noise_std,
            self.qd_meas, self.tau_meas, self._force, self._torque, self.wrench_true,
        )  # fmt: skip
        self.wrist.readings(self.wrench_true, out=self.gauges)
        if self.tip_geom >= 0:
            self.contact_force[:] = self._force_sum
            self.contact_depth_m = self._depth_max
            self.in_contact = self._depth_max > 0.0 or bool(self._force_sum.any())
        if noise is not None and self.opt.gauge_noise_std > 0:
            g = self._gauge_noise_scaled
            np.multiply(noise[2 * n :], self.opt.gauge_noise_std, out=g)
            self.gauges += g

    def _contact_now(self) -> None:
        """The tool tip's force on the environment and its penetration after the last MuJoCo step."""
        d, f6, tip = self.data, self._contact6, self.tip_geom
        total = self._force_now
        total[:] = 0.0
        depth = 0.0
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 != tip and c.geom2 != tip:
                continue
            mujoco.mj_contactForce(self.model, d, i, f6)
            # f6[:3]: the force geom1 exerts on geom2, in the contact frame (rows of c.frame: the normal,
            # pointing from geom1 to geom2, then two tangents); the tool's share has that sign if it is geom1.
            f_world = c.frame.reshape(3, 3).T @ f6[:3]
            total += f_world if c.geom1 == tip else -f_world
            depth = max(depth, -float(c.dist))
        self._depth_now = depth

    @property
    def encoder_counts_per_rev(self) -> float:
        """The simulated encoders' counts per motor revolution (the data sheet's unless perturbed)."""
        return self._cpr

    def joint_resolution(self) -> np.ndarray:
        """Joint-side quantisation step of the encoders [rad]."""
        return np.abs(2 * math.pi / (self._cpr * np.asarray([lk.motor.gear_ratio for lk in self.desc.links])))
