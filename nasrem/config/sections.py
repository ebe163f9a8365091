"""The validated run configuration as typed, frozen sections.

:func:`~nasrem.config.validation.validate` checks a run configuration and fills in its defaults;
:func:`run_sections` turns that document into the dataclasses below. A section's field names are the
schema's keys (``tests/test_config_sections.py`` holds the two equal), so each field's unit, range and
default are its entry in :data:`~nasrem.config.schema.SCHEMA`; the comments here give the unit only.
Vectors are tuples, poses :class:`Pose`, and the ``any`` keys are parsed into their own dataclasses
(:class:`Obstacle`, :class:`ObstacleMotion`, the environment's objects). Each node takes the sections
it computes from as its own configuration (:mod:`nasrem.config.nodes`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from nasrem.description.environment import EnvironmentObject, parse_environment

Vector = tuple[float, ...]


@dataclass(frozen=True)
class Pose:
    """A pose in the config's form: position [m] and roll-pitch-yaw [rad]."""

    xyz: Vector
    rpy: Vector


@dataclass(frozen=True)
class OverloadConfig:
    """``servo.overload``: the latency supervisor's thresholds (nasrem.td.overload)."""

    enabled: bool
    window_s: float  # [s]
    max_miss_rate: float  # [1]
    max_consecutive_misses: int | None  # [cycles]; None: half plant.command_timeout_cycles
    max_state_age_s: float | None  # [s]; None: from the law's delay margin
    settle_s: float  # [s]


@dataclass(frozen=True)
class ServoConfig:
    """``servo``: the servo rate and the process set-up."""

    rate_hz: float  # [Hz]
    startup_budget: bool
    cores: tuple[int, ...] | None
    lockstep_pairs: bool
    realtime_priority: int
    cpu_dma_latency_us: int  # [us]
    overload: OverloadConfig

    @property
    def period_s(self) -> float:
        """The servo period [s]."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class PlantConfig:
    """``plant``: the simulated arm's perturbations, sensors and world."""

    payload_mass_kg: float  # [kg]
    payload_com_m: Vector  # [m], tool frame
    friction_scale: float  # [1]
    environment: tuple[EnvironmentObject, ...] = field(metadata={"parse": parse_environment})
    substeps: int = field(default=1)
    tool_tip_radius_m: float = field(default=0.01)  # [m]
    initial_q: Vector | None = field(default=None)  # [rad | m]
    encoder_counts_per_rev: int | None = field(default=None)  # [counts/rev]
    velocity_noise_std: float = field(default=0.0)  # [rad/s]
    torque_noise_std: float = field(default=0.0)  # [N m]
    gauge_noise_std: float = field(default=0.0)  # [gauge units]
    seed: int = field(default=1)
    command_timeout_cycles: int = field(default=20)  # [cycles]
    brake_time_constant_s: float = field(default=0.01)  # [s]


@dataclass(frozen=True)
class SPRequestConfig:
    """``sp.request``: World Modeling's request to SP (§2.1)."""

    start_s: float  # [s] run time
    end_s: float | None  # [s] run time; None: continuous
    rate_divider: int  # [1]
    wrist_rate_divider: int  # [1] the wrist's, outside TD's force windows


@dataclass(frozen=True)
class FilterConfig:
    """``sp.filter``: the joint filter's design."""

    kind: str  # kalman | none
    position_std_rad: float | None  # [rad]; None: the encoders' quantisation
    velocity_std_rad_s: float  # [rad/s]
    accel_std_rad_s2: float  # [rad/s²]


@dataclass(frozen=True)
class ComparatorConfig:
    """``sp.comparator``: which joint readings SP believes."""

    max_jump_rad: float  # [rad]
    limit_margin_rad: float  # [rad]
    max_velocity_rad_s: float  # [rad/s]
    fault_after_cycles: int  # [cycles]


@dataclass(frozen=True)
class WristConfig:
    """``sp.wrist``: the wrist sensor's processing."""

    window: int  # [samples]
    dropout_after_s: float  # [s]
    max_residual: float  # [1], share of the reading
    residual_floor: float  # [gauge units]


@dataclass(frozen=True)
class RetuneConfig:
    """``sp.retune``: World Modeling's change of SP's filter from TD's feedback (§2.1)."""

    enabled: bool
    still_accel_std_rad_s2: float  # [rad/s²]
    still_after_s: float  # [s]
    max_rest_speed_rad_s: float  # [rad/s]


@dataclass(frozen=True)
class SPConfig:
    """``sp``: Level-1 Sensory Processing."""

    request: SPRequestConfig
    filter: FilterConfig
    comparator: ComparatorConfig
    wrist: WristConfig
    retune: RetuneConfig


@dataclass(frozen=True)
class KinematicsConfig:
    """``wm.kinematics``: the damped inverse (Nakamura)."""

    w0: float  # [1], manipulability
    lambda_max: float  # [1]
    inverse: str  # singularity_robust | block_triangular


@dataclass(frozen=True)
class PeriodConfig:
    """A support's period (``wm.dynamics``, ``wm.coordinator``)."""

    period_s: float  # [s]


@dataclass(frozen=True)
class AvoidanceConfig:
    """``wm.avoidance``."""

    points_per_link: int


@dataclass(frozen=True)
class PayloadConfig:
    """``wm.payload``: the payload estimate (§2.4.3)."""

    estimate: bool
    forgetting: float  # [1] per dynamics period
    filter_hz: float  # [Hz]
    adapt: bool
    adapt_min_updates: int  # [updates]
    adapt_max_mass_std_kg: float  # [kg]


@dataclass(frozen=True)
class WMConfig:
    """``wm``: World Modeling's supports."""

    kinematics: KinematicsConfig
    dynamics: PeriodConfig
    coordinator: PeriodConfig
    avoidance: AvoidanceConfig
    stale_after_periods: float  # [periods]
    payload: PayloadConfig


@dataclass(frozen=True)
class CoordinatesConfig:
    """A coordinate system (``td.C_z``, ``operator.C_o``): its kind and frames (None: the robot's)."""

    kind: str  # joint | end_effector | world
    T_w: Pose | None
    T_ee: Pose | None


@dataclass(frozen=True)
class GainsConfig:
    """``td.gains``: the control laws' gains (per-joint ones expanded to one per joint where a law reads them)."""

    kp: Vector  # [1/s²]
    kv: Vector  # [1/s]
    kp_cartesian: Vector  # [1/s²]
    kv_cartesian: Vector  # [1/s]
    k_posture: float  # [1/s²]
    k_posture_rate: float  # [1/s]
    pd_kp: Vector | None  # [N m/rad]; None: from the inertia (pd_omega)
    pd_kv: Vector | None  # [N m s/rad]
    kf_force: float  # [1]
    ki_force: float  # [1/s]
    kv_force: float  # [1/s]
    pd_omega: float  # [rad/s]


@dataclass(frozen=True)
class ForceConfig:
    """``td.force``: hybrid_force's force task (nasrem.td.force_task); directions in C_z axes."""

    after_plan: bool
    direction: Vector  # [1]
    set_point_n: float  # [N]
    approach_speed_m_s: float  # [m/s]
    approach_max_travel_m: float  # [m]
    contact_n: float  # [N]
    ramp_s: float  # [s]
    press_s: float  # [s]
    slide_m: Vector  # [m]
    slide_s: float  # [s]
    release_s: float  # [s]
    retract_m: float  # [m]
    retract_s: float  # [s]
    end_dwell_s: float  # [s]
    limit_n: float  # [N]
    max_pause_s: float  # [s]
    contact_lost_fraction: float  # [1]
    contact_lost_s: float  # [s]
    max_penetration_m: float  # [m]


@dataclass(frozen=True)
class TrajectoryConfig:
    """``td.trajectory``: the plan's waypoints (joint [rad | m], or xyz [m] + rpy [rad] in C_z)."""

    space: str  # joint | cartesian
    waypoints: tuple[Vector, ...]
    generate: str  # none | sweep
    sweep_fraction: float  # [1]
    speed_fraction: float  # [1]
    segment_s: Vector  # [s], one per segment
    dwell_s: float  # [s]


@dataclass(frozen=True)
class HoldConfig:
    """``td.hold``: the safe hold."""

    kv: Vector  # [N m s/rad], one per joint


@dataclass(frozen=True)
class TDConfig:
    """``td``: Servo Task Decomposition."""

    servo_algorithm: str
    C_z: CoordinatesConfig
    gains: GainsConfig
    force: ForceConfig
    trajectory: TrajectoryConfig
    posture: Vector | None  # [rad | m]; None: the start configuration
    hold: HoldConfig
    switch_blend_s: float  # [s]

    @property
    def cartesian_plan(self) -> bool:
        """Whether the plan's waypoints are poses."""
        return self.trajectory.space != "joint"


@dataclass(frozen=True)
class ScriptConfig:
    """``operator.script``: the scripted master's motion, per C_o direction."""

    amplitude: Vector  # [m, rad]
    frequency_hz: Vector  # [Hz]
    ramp_s: float  # [s]
    press_n: float  # [N]


@dataclass(frozen=True)
class OperatorConfig:
    """``operator``: Op_algorithm, C_o and the input device (§2.2)."""

    algorithm: str  # autonomous | teleoperation | shared
    C_o: CoordinatesConfig
    R_o: Vector  # [1] per C_o direction
    shared_weight: float  # [1]
    rate_hz: float  # [Hz]
    max_speed: Vector  # [m/s, rad/s]
    max_accel: Vector  # [m/s², rad/s²]
    joint_limit_fraction: float  # [1]
    input: str  # scripted | keyboard
    script: ScriptConfig
    keyboard_step: float  # [m | rad]


@dataclass(frozen=True)
class ObstacleMotion:
    """One entry of ``prim.obstacle_motion``: obstacle ``index`` moves by amplitude · sin(2π (t - start) / period)."""

    index: int
    amplitude: Vector  # [m], world
    period_s: float  # [s]
    start_s: float  # [s]


@dataclass(frozen=True)
class PrimConfig:
    """``prim``: the Level-2 (Prim) stand-in."""

    rate_hz: float  # [Hz]
    obstacle_motion: tuple[ObstacleMotion, ...]


@dataclass(frozen=True)
class L2Config:
    """``l2``: the Level-2 command interface (nasrem.l2)."""

    rate_hz: float  # [Hz]
    queue_depth: int
    max_commands_per_s: float  # [1/s]
    torque_fraction: float  # [1]
    limit_margin: float  # [rad | m]
    collision_margin_m: float  # [m]
    lease_timeout_s: float  # [s]


@dataclass(frozen=True)
class GoalsConfig:
    """``goals``: what the run is meant to achieve (None: no goal)."""

    rms_joint_error_rad: float | None  # [rad]
    max_joint_error_rad: float | None  # [rad]
    rms_cartesian_error_m: float | None  # [m]
    max_cartesian_error_m: float | None  # [m]
    miss_rate: float | None  # [1]
    diverged_joint_error_rad: float | None  # [rad]
    diverged_cartesian_error_m: float | None  # [m]


@dataclass(frozen=True)
class ViewerConfig:
    """``viewer``: the Rerun viewer process."""

    period_s: float  # [s]
    rate_3d_hz: float  # [Hz]
    path_rate_hz: float  # [Hz]
    nice: int
    idle_policy: bool
    pace_timeout_s: float  # [s]
    final_wait_s: float  # [s]


@dataclass(frozen=True)
class Obstacle:
    """One sphere of ``obstacles`` (local avoidance), in the world frame."""

    center: Vector  # [m]
    radius: float  # [m]
    eta: float  # [1], repulsion gain
    rho0: float  # [m], influence distance


@dataclass(frozen=True)
class ReplayConfig:
    """A replay's source (``nasrem replay``): the recording and its pacing."""

    path: str
    rate: float  # [1] of real time; 0: as fast as possible
    step: bool  # advance on Enter


#: The robot as the config names it: a shipped name, a file's path, or a mapping (nasrem.description).
RobotSource = str | dict[str, Any]


@dataclass(frozen=True)
class RunSections:
    """The whole validated run, typed. ``document`` is the validated dict itself: what the summary
    records and what a ``nasrem set`` is revalidated against as a whole (nasrem.requests)."""

    robot: RobotSource
    dof: int
    clock: str
    duration_s: float | None  # [s]
    servo: ServoConfig
    plant: PlantConfig
    sp: SPConfig
    wm: WMConfig
    td: TDConfig
    operator: OperatorConfig
    prim: PrimConfig
    l2: L2Config
    goals: GoalsConfig
    viewer: ViewerConfig
    obstacles: tuple[Obstacle, ...]
    start_q: Vector | None  # [rad | m], resolved by the node set (nasrem.initial.with_start_configuration)
    replay: ReplayConfig | None
    document: dict[str, Any] = field(repr=False, compare=False)


def run_sections(cfg: dict[str, Any]) -> RunSections:
    """The typed sections of the validated run configuration ``cfg`` (:func:`~nasrem.config.validate`'s result)."""
    tree = {**cfg, "start_q": cfg.get("start_q"), "replay": cfg.get("replay"), "document": cfg}
    return build(RunSections, tree)


def section_of(cls: type[Any], tree: dict[str, Any]) -> Any:
    """One section from its validated sub-tree (e.g. ``section_of(ForceConfig, cfg["td"]["force"])``)."""
    return build(cls, tree)


_HINTS: dict[type[Any], dict[str, Any]] = {}


def _hints(cls: type[Any]) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def build(cls: type[Any], tree: dict[str, Any]) -> Any:
    """Dataclass ``cls`` from a validated tree: each field from the key of its name, converted by its type."""
    hints = _hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        parse = f.metadata.get("parse")
        value = tree.get(f.name)
        values[f.name] = parse(value) if parse is not None else _convert(hints[f.name], value)
    return cls(**values)


def _convert(tp: Any, value: Any) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        if len(args) == 1:
            return _convert(args[0], value)
        return value  # (RobotSource: as given)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return build(tp, value)
    if origin is tuple:
        items = typing.get_args(tp)
        if len(items) == 2 and items[1] is Ellipsis:
            return tuple(_convert(items[0], v) for v in value)
        return tuple(_convert(a, v) for a, v in zip(items, value, strict=True))
    if tp is float:
        return float(value)
    if tp is int:
        return int(value)
    if tp is bool:
        return bool(value)
    return value
