"""The run configuration's schema: every key with its kind, default, documentation (units) and allowed range."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from nasrem.interfaces.vocabulary import ALGORITHM_IDS

SERVO_ALGORITHMS = tuple(ALGORITHM_IDS)


CLOCKS = ("realtime", "lockstep")


#: The servo algorithms whose law needs no model of the arm's dynamics (nasrem.td.executor).
MODEL_FREE_ALGORITHMS = ("pd",)


#: What every other law reads of the dynamics support: on a robot without dynamics those terms are zero.
DYNAMICS_TERMS = {
    "pd_gravity": "g",
    "computed_torque": "A, C and g",
    "feedforward": "tau_model (A, C, g)",
    "operational_space": "Lambda, mu and p (A, C, g)",
    "resolved_rate": "g (its joint PD + gravity)",
    "hybrid_force": "Lambda, mu and p (A, C, g)",
}


@dataclass(frozen=True)
class Field:
    """One configuration value: ``kind`` is float, int, bool, str, choice, vector, vectors, pose, any."""

    kind: str
    default: Any = None
    doc: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    size: int | None = None  # vector length; None: any (checked against the robot later)
    nullable: bool = False
    soft_hi: float | None = None  # above this: allowed with a warning


def _f(default: float | None, doc: str, lo: float | None = None, hi: float | None = None, **kw: Any) -> Field:
    return Field("float", default, doc, lo, hi, **kw)


POSE = Field("pose", None, "a pose {xyz: [m], rpy: [rad]}", nullable=True)


SCHEMA: dict[str, Any] = {
    "robot": Field(
        "robot",
        None,
        "a shipped robot name, a path to a robot YAML, URDF or MJCF, or a mapping {file, base_link, tip_link, "
        "tool, locked, joints, sensors} (nasrem.description.robot_file), or {description: <name or YAML>, tool, "
        "sensors}: a YAML robot with the run's own tool (frame, mass, com, inertia) and sensor sheet",
    ),
    "duration_s": _f(None, "run length [s]; default: the trajectory's own length; 0: until Ctrl-C", 0.0, nullable=True),
    "clock": Field("choice", "realtime", "realtime (wall clock) or lockstep (the arm's time drives)", choices=CLOCKS),
    "servo": {
        "rate_hz": _f(
            1000.0,
            "servo rate [Hz]; auto: the highest of 1000, 500, 250, 200, 100 Hz the start-up budget fits on "
            "this host (real time; lockstep runs take 1000)",
            50.0,
            4000.0,
        ),
        "startup_budget": Field(
            "bool",
            True,
            "before a real-time run enables the arm: refuse to start when the servo chain's measured compute "
            "does not fit the servo period, or another real-time run shares the cores (off: start anyway; "
            "the latency supervisor then holds the arm when the chain is starved)",
        ),
        "cores": Field("vector", None, "CPUs to pin the node set to", nullable=True),
        "lockstep_pairs": Field(
            "bool",
            True,
            "in lockstep, pin the arm and SP to one CPU and kinematics and the executor to another (the first "
            "two of servo.cores, or of the CPUs the run may use): two of the chain's four hand-offs then stay "
            "on one core (off: the scheduler places them)",
        ),
        "realtime_priority": Field("int", 0, "SCHED_FIFO priority of the servo-rate nodes (0: off)", 0, 99),
        "cpu_dma_latency_us": Field(
            "int",
            0,
            "hold this PM-QoS CPU wake-up latency [us] while the run lasts (0: idle CPUs poll; -1: no request)",
            -1,
            10_000,
        ),
        # The latency supervisor (nasrem.td.overload): a starved servo chain holds the arm.
        "overload": {
            "enabled": Field("bool", True, "hold the arm when the servo chain is starved (off: never)"),
            "window_s": _f(0.5, "window the miss rate is taken over [s]", 0.01, 60.0),
            "max_miss_rate": _f(
                0.05, "largest fraction of the window's samples without a command in time before a hold", 0.0, 1.0
            ),
            "max_consecutive_misses": Field(
                "int",
                None,
                "most samples in a row without a command in time before a hold [cycles]; default: half "
                "plant.command_timeout_cycles (the executor holds before the drives brake)",
                1,
                100000,
                nullable=True,
            ),
            "max_state_age_s": _f(
                None,
                "oldest state a command may be computed from [s]; default: a quarter of the control law's "
                "delay margin (from its gains), at least two servo periods",
                0.0,
                10.0,
                nullable=True,
            ),
            "settle_s": _f(0.5, "the chain healthy for this long before the hold ends [s]", 0.0, 60.0),
        },
    },
    "plant": {
        "payload_mass_kg": _f(0.0, "payload carried by the simulated arm's tool [kg]", 0.0, 100.0),
        "payload_com_m": Field("vector", [0.0, 0.0, 0.0], "payload centre of mass in the tool frame [m]", size=3),
        "friction_scale": _f(1.0, "scale of the plant's friction against the model's", 0.0, 10.0),
        "environment": Field(
            "any",
            [],
            "fixed objects the tool tip can touch: [{name, box: [m] | sphere: m, pose: {xyz, rpy} (world), "
            "solref, solimp, friction}] (nasrem.description.environment)",
        ),
        "substeps": Field(
            "int",
            1,
            "MuJoCo integration steps per servo period, the command held over them (stiff contacts want a "
            "finer step than the servo period)",
            1,
            64,
        ),
        "tool_tip_radius_m": _f(0.01, "radius of the tool-tip sphere that touches the environment [m]", 1e-4, 0.5),
        "initial_q": Field(
            "vector",
            None,
            "initial joint positions (default: the first waypoint; Cartesian: the IK seed)",
            nullable=True,
        ),
        "encoder_counts_per_rev": Field(
            "int",
            None,
            "the simulated encoders' resolution [counts/rev], a deliberate plant-side perturbation of the "
            "robot's data sheet (sensors.encoders.counts_per_rev, which SP uses); default: the data sheet's",
            16,
            2**31,
            nullable=True,
        ),
        "velocity_noise_std": _f(0.002, "joint velocity sensor noise [rad/s]", 0.0, 10.0),
        "torque_noise_std": _f(0.02, "joint torque sensor noise [N m]", 0.0, 100.0),
        "gauge_noise_std": _f(0.002, "wrist strain-gauge noise [gauge units]", 0.0, 10.0),
        "seed": Field("int", 1, "noise seed (lockstep runs are bit-identical for the same seed)", 0, 2**31),
        "command_timeout_cycles": Field(
            "int",
            20,
            "the drives brake when the newest command was computed from a sample more than this many servo "
            "periods old [cycles] (libfranka: 20 at 1 kHz)",
            1,
            100000,
        ),
        "brake_time_constant_s": _f(
            0.01,
            "the drives' brake: damping tau = -M(q) qd / T that slows every joint with this time constant "
            "[s] (at least two servo periods are used)",
            1e-4,
            10.0,
        ),
    },
    "sp": {
        # World Modeling's request to SP (wm.sp_request, §2.1): when to process readings and how often.
        "request": {
            "start_s": _f(0.0, "start criterion: SP processes the arm's readings from this run time on [s]", 0.0),
            "end_s": _f(
                None,
                "end criterion: ... up to this run time [s] (null: continuous, the default mode)",
                0.0,
                nullable=True,
            ),
            "rate_divider": Field(
                "int", 1, "update rate: SP processes every k-th reading (the servo rate / k)", 1, 1000
            ),
            "wrist_rate_divider": Field(
                "int",
                1,
                "update rate of the wrist readings while TD's law does not use the wrench: every k-th "
                "processed reading (TD's feedback starts and ends the windows at every reading: a force "
                "task's approach to its retract, force reflection to the operator); 1: every reading "
                "always. Whether it is 1 is fixed for a run",
                1,
                100,
            ),
        },
        "filter": {
            "kind": Field(
                "choice", "kalman", "joint filter: kalman (steady-state, filterpy) or none", choices=("kalman", "none")
            ),
            "position_std_rad": _f(
                None, "encoder noise for the filter design [rad] (default: quantisation)", 1e-12, 1.0, nullable=True
            ),
            "velocity_std_rad_s": _f(0.004, "velocity measurement noise for the filter design [rad/s]", 1e-9, 10.0),
            "accel_std_rad_s2": _f(200.0, "process noise: white acceleration [rad/s²]", 1e-6, 1e4),
        },
        "comparator": {
            "max_jump_rad": _f(0.05, "largest believable change between prediction and reading [rad]", 1e-6, 10.0),
            "limit_margin_rad": _f(0.1, "readings beyond the joint limits by more than this are rejected", 0.0, 10.0),
            "max_velocity_rad_s": _f(20.0, "readings faster than this are rejected [rad/s]", 0.1, 1000.0),
            "fault_after_cycles": Field("int", 20, "consecutive rejected readings before SP reports ERROR", 1, 10000),
        },
        "wrist": {
            "window": Field(
                "int", 8, "temporal integration of wrist readings over this many samples (1: off)", 1, 1000
            ),
            "dropout_after_s": _f(0.01, "no fresh wrist reading for this long: wrist data is stale [s]", 0.001, 10.0),
            "max_residual": _f(
                0.1,
                "gauge comparator: a reading whose part outside the calibration's six-dimensional space exceeds "
                "this share of it (plus residual_floor) is rejected (a gauge out of line; the shipped sensors' spread "
                "leaves at most 0.04)",
                0.0,
                10.0,
            ),
            "residual_floor": _f(0.05, "gauge comparator: the residual always allowed [gauge units]", 0.0, 1e3),
        },
        # A change of SP's setting from Task Decomposition's feedback (§2.1): World Modeling asks SP for a
        # quieter joint filter while TD reports its plan still and the arm is at rest, and for the
        # configured one (sp.filter) as soon as either moves.
        "retune": {
            "enabled": Field(
                "bool",
                False,
                "World Modeling retunes SP's joint filter from TD's feedback (fixed for a run: it adds the "
                "coordinator's inputs td.setpoint and sp.joint_state)",
            ),
            "still_accel_std_rad_s2": _f(
                2.0, "the filter's process noise while TD's plan is still and the arm at rest [rad/s²]", 1e-6, 1e4
            ),
            "still_after_s": _f(0.05, "TD's plan still and the arm at rest this long before the retune [s]", 0.0, 10.0),
            "max_rest_speed_rad_s": _f(
                0.02,
                "the arm is at rest while every joint's estimated speed is below this [rad/s]; faster (a push, "
                "a contact) brings the configured filter back",
                1e-6,
                10.0,
            ),
        },
    },
    "wm": {
        "kinematics": {
            "w0": _f(0.01, "manipulability below which the inverse is damped (Nakamura)", 0.0, 10.0),
            "lambda_max": _f(0.02, "damping at a singularity", 0.0, 10.0),
            "inverse": Field(
                "choice",
                "singularity_robust",
                "the kinematics support's J⁻¹: singularity_robust (damped, §5.2), or block_triangular (a 6-joint "
                "arm with a spherical wrist: the wrist-centre Jacobian's two 3x3 blocks, §4.1.2; the damped "
                "inverse where the manipulability is below w0)",
                choices=("singularity_robust", "block_triangular"),
            ),
        },
        "dynamics": {
            "period_s": _f(0.012, "dynamics refresh period [s] (the note: 10-16 ms)", 0.0005, 0.1, soft_hi=0.016),
        },
        "coordinator": {"period_s": _f(0.01, "coordinator period [s]", 0.001, 1.0)},
        "avoidance": {
            "points_per_link": Field("int", 4, "sample points per link for the obstacle distance", 1, 64),
        },
        "stale_after_periods": _f(3.0, "a support record older than this many of its periods is stale", 1.0, 1000.0),
        "payload": {
            "estimate": Field("bool", False, "estimate the tool payload online from τ_act (§2.4.3, adaptive control)"),
            "forgetting": _f(0.995, "recursive least squares forgetting factor per dynamics period", 0.5, 1.0),
            "filter_hz": _f(
                5.0, "cutoff of the low-pass on the payload regressor and torque [Hz] (< 1 / (2 period_s))", 0.1, 100.0
            ),
            "adapt": Field(
                "bool",
                False,
                "adaptive control (§2.4.3): fold the estimated payload into the dynamics terms (A, b, g, τ_model, "
                "the operational-space terms); needs estimate",
            ),
            "adapt_min_updates": Field(
                "int", 5, "adapt: take an estimate only after this many updates (one per dynamics period)", 1, 100000
            ),
            "adapt_max_mass_std_kg": _f(
                0.5, "adapt: take an estimate only while its mass standard deviation is at most this [kg]", 0.0, 1e3
            ),
        },
    },
    "td": {
        "servo_algorithm": Field("choice", "computed_torque", "the executor's control law", choices=SERVO_ALGORITHMS),
        "C_z": {
            "kind": Field(
                "choice", "joint", "coordinate system of the task (table 2)", choices=("joint", "end_effector", "world")
            ),
            "T_w": POSE,
            "T_ee": POSE,
        },
        "gains": {
            "kp": Field("vector", [400.0], "joint position gain [1/s²] (one value or one per joint)"),
            "kv": Field("vector", [40.0], "joint velocity gain [1/s]"),
            "kp_cartesian": Field("vector", [400.0], "Cartesian position gain [1/s²] (1 or 6 values)"),
            "kv_cartesian": Field("vector", [40.0], "Cartesian velocity gain [1/s]"),
            "k_posture": _f(20.0, "null-space posture gain [1/s²]", 0.0, 1e4),
            "k_posture_rate": _f(2.0, "resolved rate: null-space posture rate gain [1/s]", 0.0, 1e3),
            "pd_kp": Field(
                "vector",
                None,
                "joint stiffness of the torque-gain laws (pd, pd_gravity, feedforward, resolved rate's joint PD) "
                "[N m/rad]; default: from the robot's inertia (pd_omega)",
                nullable=True,
            ),
            "pd_kv": Field(
                "vector",
                None,
                "their joint damping [N m s/rad]; default: from the robot's inertia (pd_omega)",
                nullable=True,
            ),
            "kf_force": _f(
                0.1,
                "hybrid_force: proportional gain on the force error [1] (below 1: the wrench is the filtered one)",
                0.0,
                10.0,
            ),
            "ki_force": _f(700.0, "hybrid_force: integral gain on the force error [1/s]", 0.0, 1e4),
            "kv_force": _f(
                10.0, "hybrid_force: active damping along the force direction, times Lambda [1/s]", 0.0, 1e4
            ),
            "pd_omega": _f(
                30.0,
                "where pd_kp / pd_kv are not given [rad/s]: made per joint from the robot's inertia at the start, "
                "diag(A) ω² and 2 diag(A) ω (critically damped at ω: one fixed torque gain is stiff for a heavy "
                "joint and unstable for a light wrist)",
                0.1,
                1000.0,
            ),
        },
        "force": {
            # The force task of hybrid_force (nasrem.td.force_task), after the Cartesian plan's end.
            "after_plan": Field(
                "bool",
                True,
                "run this force task after the configured plan's end (false: only Level-2 force segments run "
                "one, each from these values with the segment's own, and motions are taken as commands)",
            ),
            "direction": Field(
                "vector",
                [0.0, 0.0, -1.0],
                "the force-controlled direction in C_z axes: the tool pushes along it (normalised)",
                size=3,
            ),
            "set_point_n": _f(20.0, "force the tool exerts along the direction while pressing [N]", 0.1, 1000.0),
            "approach_speed_m_s": _f(0.0025, "approach: speed along the direction until contact [m/s]", 1e-4, 0.5),
            "approach_max_travel_m": _f(
                0.03, "approach: no contact within this travel is a safety event (no_contact) [m]", 1e-4, 1.0
            ),
            "contact_n": _f(2.0, "contact is a force along the direction above this [N]", 0.01, 1000.0),
            "ramp_s": _f(0.1, "press: the force set point ramps from the contact force to set_point_n [s]", 0.0, 10.0),
            "press_s": _f(0.5, "press: time at the set point before sliding [s]", 0.0, 60.0),
            "slide_m": Field(
                "vector", [0.1, 0.0, 0.0], "slide: displacement across the surface in C_z axes [m] (0: none)", size=3
            ),
            "slide_s": _f(2.5, "slide: its duration [s]", 0.01, 60.0),
            "release_s": _f(0.1, "release: the force set point ramps down to zero [s]", 0.0, 10.0),
            "retract_m": _f(0.05, "retract: distance back against the direction [m]", 0.0, 1.0),
            "retract_s": _f(1.0, "retract: its duration [s]", 0.01, 60.0),
            "end_dwell_s": _f(0.5, "rest at the retracted pose at the end [s]", 0.0, 60.0),
            "limit_n": _f(
                60.0, "a wrench on the tool beyond this force [N] holds the arm (safety event force_limit)", 0.1, 1e4
            ),
            "max_pause_s": _f(
                0.02,
                "a hold for another reason (stale inputs, overload) pauses the task; longer than this ends it [s]",
                0.0,
                10.0,
            ),
            "contact_lost_fraction": _f(
                0.25,
                "contact lost: the force along the direction below this share of its set point ...",
                0.0,
                1.0,
            ),
            "contact_lost_s": _f(0.02, "... for this long [s] holds the arm (safety event contact_lost)", 0.001, 10.0),
            "max_penetration_m": _f(
                0.003,
                "contact lost too: the tool moved on along the direction this far past where contact began [m]",
                1e-4,
                1.0,
            ),
        },
        "trajectory": {
            "space": Field(
                "choice",
                "joint",
                "waypoints in joint space or Cartesian (xyz + rpy in C_z)",
                choices=("joint", "cartesian"),
            ),
            "waypoints": Field("vectors", None, "list of waypoints (joint: N values; cartesian: xyz + rpy)"),
            "generate": Field(
                "choice",
                "none",
                "sweep: joint waypoints made from the robot's own limits (each joint out and back by "
                "sweep_fraction of its range around the start), segment times from its speed and "
                "acceleration limits (speed_fraction of them); none: the waypoints given",
                choices=("none", "sweep"),
            ),
            "sweep_fraction": _f(0.25, "sweep: the share of each joint's range it moves out and back", 0.01, 0.5),
            "speed_fraction": _f(
                0.5, "sweep: the share of the speed and acceleration limits the plan may reach", 0.01, 1.0
            ),
            "segment_s": Field("vector", [2.0], "duration of each segment [s] (one value or one per segment)"),
            "dwell_s": _f(0.5, "rest at the start and at the end [s]", 0.0, 60.0),
        },
        "posture": Field(
            "vector", None, "null-space posture for redundant arms (default: the initial q)", nullable=True
        ),
        "hold": {
            "kv": Field("vector", [20.0], "damping of the safe hold [N m s/rad] (1 or N values)"),
        },
        "switch_blend_s": _f(
            0.05, "bumpless switching: the torque step at a switch fades out over this time [s]", 0.0, 5.0
        ),
    },
    "obstacles": Field("any", [], "spheres for local avoidance: [{center: [m], radius: m, eta, rho0: m}]"),
    "robot_check": Field(
        "bool",
        True,
        "the robot's self-test before the first torque: model against plant and finite differences "
        "(nasrem.run.robot_check); false skips it",
    ),
    "operator": {
        "algorithm": Field(
            "choice",
            "autonomous",
            "Op_algorithm (§2.2): who gives the set points",
            choices=("autonomous", "teleoperation", "shared"),
        ),
        "C_o": {
            "kind": Field(
                "choice",
                "world",
                "the operator's coordinate system (table 2)",
                choices=("joint", "end_effector", "world"),
            ),
            "T_w": POSE,
            "T_ee": POSE,
        },
        "R_o": Field(
            "vector",
            [1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
            "which C_o directions [x y z rx ry rz] the operator commands (1) or leaves free (0)",
            size=6,
        ),
        "shared_weight": _f(0.5, "shared control: weight of the operator's set point against the planner's", 0.0, 1.0),
        "rate_hz": _f(100.0, "input device rate [Hz]", 1.0, 1000.0),
        # The input device's set points are shaped before job assignment (nasrem.operator.input_shaping).
        "max_speed": Field(
            "vector",
            [0.25, 0.5],
            "Cartesian C_o: the set point's speed limit [m/s, rad/s] (translation, rotation)",
            size=2,
        ),
        "max_accel": Field(
            "vector", [1.0, 2.0], "Cartesian C_o: the set point's acceleration limit [m/s², rad/s²]", size=2
        ),
        "joint_limit_fraction": _f(
            0.5,
            "joint C_o: the set point's limits as this share of the robot's joint speed and acceleration limits",
            0.01,
            1.0,
        ),
        "input": Field(
            "choice",
            "scripted",
            "input device: scripted motion, keyboard (a person at nasrem teleop on this host), or remote (nasrem "
            "teleop zenoh:<endpoint> on another host, through the run's bridge, which then writes op.device)",
            choices=("scripted", "keyboard", "remote"),
        ),
        "script": {
            "amplitude": Field(
                "vector",
                [0.05, 0.05, 0.0, 0.0, 0.0, 0.0],
                "scripted master motion: amplitude per C_o direction [m, rad] (1 or 6 / N values)",
            ),
            "frequency_hz": Field(
                "vector", [0.2, 0.3, 0.0, 0.0, 0.0, 0.0], "scripted master motion: frequency per direction [Hz]"
            ),
            "ramp_s": _f(1.0, "the scripted motion fades in over this time [s]", 0.0, 60.0),
            "press_n": _f(
                0.0,
                "hybrid_force in teleoperation or shared control: the scripted master's press force along "
                "td.force.direction [N], faded in with the motion (the operator's f_0)",
                0.0,
                1000.0,
            ),
        },
        "keyboard_step": _f(0.01, "keyboard: displacement per key press [m or rad]", 1e-5, 1.0),
    },
    "goals": {  # what the run is meant to achieve (nasrem.run.goals): reported, a divergence fails the run
        "rms_joint_error_rad": _f(
            5e-3, "joint tracking RMS goal [rad] (the summary's max_i |e_i| per sample)", 0.0, nullable=True
        ),
        "max_joint_error_rad": _f(2e-2, "joint tracking max goal [rad]", 0.0, nullable=True),
        "rms_cartesian_error_m": _f(5e-3, "tool position RMS goal [m]", 0.0, nullable=True),
        "max_cartesian_error_m": _f(2e-2, "tool position max goal [m]", 0.0, nullable=True),
        "miss_rate": _f(
            0.01, "executor deadline misses goal, a fraction of its cycles (real time)", 0.0, 1.0, nullable=True
        ),
        "diverged_joint_error_rad": _f(
            0.5, "a joint error beyond this is a failed run: exit 1 [rad]", 0.0, nullable=True
        ),
        "diverged_cartesian_error_m": _f(
            0.3, "a tool position error beyond this is a failed run: exit 1 [m]", 0.0, nullable=True
        ),
    },
    "viewer": {  # read only when --rerun is not off (nasrem.viewer.viewer_node)
        "period_s": _f(0.1, "how often the viewer drains the history rings [s]", 0.01, 2.0),
        "rate_3d_hz": _f(25.0, "arm, tool frame and wrench arrows in the 3D view [Hz]", 0.1, 1000.0),
        "path_rate_hz": _f(100.0, "points of the tool paths [Hz]", 0.1, 4000.0),
        "nice": Field("int", 10, "added to the viewer process's nice value (below the servo chain)", 0, 19),
        "idle_policy": Field(
            "bool",
            True,
            "real time: the viewer and its Rerun threads run under SCHED_IDLE, on what the servo chain leaves "
            "of the cores (a core busy only with the viewer counts as idle to a waking chain process); the "
            "history rings hold 65 s for it to catch up",
        ),
        "pace_timeout_s": _f(0.3, "lockstep: longest wait per cycle for the chain to catch up [s]", 0.0, 0.8),
        "final_wait_s": _f(3.0, "lockstep: longest wait at the end for the chain's last tick [s]", 0.0, 30.0),
    },
    "prim": {
        "rate_hz": _f(50.0, "Level 2 (Prim) stand-in's rate [Hz]", 1.0, 1000.0),
        "obstacle_motion": Field("any", [], "scripted obstacle motion: [{index, amplitude: [m]*3, period_s, start_s}]"),
    },
    # The Level-2 command interface (nasrem.l2): clients' commands, checked before they are accepted.
    "l2": {
        "rate_hz": _f(
            100.0, "the command interface's rate [Hz] (it answers clients and feeds the executor)", 1.0, 1000.0
        ),
        "queue_depth": Field(
            "int", 8, "accepted commands waiting for the executor at most (more: rejected: queue full)", 1, 1000
        ),
        "max_commands_per_s": _f(
            50.0, "commands one client may send per second (more: rejected: too fast)", 0.1, 10000.0
        ),
        "torque_fraction": _f(0.8, "a path may need at most this share of each joint's torque limit", 0.05, 1.0),
        "limit_margin": _f(0.01, "a path keeps this far inside each joint's limits [rad | m]", 0.0, 1.0),
        "collision_margin_m": _f(0.005, "a path keeps the arm this far from itself and the environment [m]", 0.0, 1.0),
        "lease_timeout_s": _f(
            0.0, "a lease holder silent for this long loses the lease [s] (0: only when its process ends)", 0.0, 3600.0
        ),
    },
    # The Zenoh bridge (nasrem.bridge; nasrem run --bridge zenoh, nasrem bridge): loopback, read-only by default.
    "bridge": {
        "listen": Field("any", ["tcp/127.0.0.1:7447"], "Zenoh endpoints the bridge listens on (default: loopback)"),
        "connect": Field("any", [], "Zenoh endpoints (routers, peers) the bridge connects to"),
        "commands": Field(
            "bool", False, "take commands and sets over Zenoh (off: read-only; on a non-loopback listen it needs auth)"
        ),
        "records": Field(
            "any",
            {"sp.joint_state": 100, "td.command": 50, "td.setpoint": 50, "td.progress": 20, "l2.state": 10},
            "records published under nasrem/<run>/rec/<record>, each at most at its rate [Hz]",
        ),
        "rate_hz": _f(100.0, "the bridge's publishing loop [Hz] (a record's own rate is at most this)", 1.0, 2000.0),
        "nice": Field("int", 10, "the bridge process's niceness: it yields the cores to the servo chain", 0, 19),
        "device_timeout_s": _f(
            0.25,
            "operator.input: remote: a remote input device silent this long is held (its client sends a "
            "heartbeat every 50 ms; a vanished liveliness token holds it at once) [s]",
            0.1,
            10.0,
        ),
        "auth": {
            "dictionary_file": Field(
                "str", None, "Zenoh user-password authentication: user:password lines", nullable=True
            ),
            "user": Field("str", None, "the bridge's own user name, when its peers check it", nullable=True),
            "password": Field("str", None, "the bridge's own password", nullable=True),
        },
        "access_control": Field(
            "any", None, "Zenoh's access_control section (rules, subjects, policies)", nullable=True
        ),
        "zenoh": Field("any", {}, "more Zenoh configuration: {path: value}, e.g. TLS (transport/link/tls/...)"),
    },
}
