"""The interfaces of NIST TN 1258 fig. 4 as records of the global data system.

One record per arrow of fig. 4 (and per support computation of fig. 5), each with exactly one writer
process, sized from the robot's DOF. The table below is the contract between the processes; every
other module finds its records here by name.

=====================  ==============  =======================================================================
record                 writer          content (§ of the note)
=====================  ==============  =======================================================================
``hw.sensors``         ``arm``         raw readings: encoder counts, joint velocities and torques, wrist
                                       strain gauges, sensor ids, timestamps (§2.1, table 1); the drives'
                                       state (off / on / braking: the command watchdog)
``sp.joint_state``     ``sp``          filtered θ, θ̇, τ, validity, sensor ids, timestamps (SP → WM, §2.1)
``sp.wrist``           ``sp``          wrist wrench from the gauges, temporally integrated (§2.1, §3)
``wm.sp_request``      ``coordinator`` WM → SP requests: start/end criteria, update rate, filter and comparator
                                       parameters (§2.1)
``wm.activation``      ``coordinator`` which support computations are active for the current Servo_algorithm
                                       and their health (§4, fig. 5)
``wm.kinematics``      ``kinematics``  z, ż, wrench in C_z, Jacobian, damped inverse, null-space projector
                                       (§2.4.3, §4.1)
``wm.dynamics``        ``dynamics``    A, C (b = C θ̇), g, friction, τ_model; A′ (Λ), b′ (μ), g′ (p), J̄ for
                                       operational space; payload estimate (§4.1.2, §4.2, §2.4.3)
``wm.avoidance``       ``avoidance``   τ_avd and the distance to the nearest obstacle (§4.3)
``td.params``          ``executor``    Servo_algorithm and C_z (TD → WM, §2.2, §2.4.3)
``td.setpoint``        ``executor``    planned z_d, ż_d, z̈_d and jerk (TD planning → WM, §2.4.2), the plan's
                                       own time (paused while TD holds; read back by a restarted executor)
``td.command``         ``executor``    τ_act of the cycle (TD → WM and → the arm, §2.4.3)
``op.params``          ``operator``    C_o, Op_algorithm, R_o, T_w, T_ee (operator → WM, §2.2, table 2)
``op.setpoint``        ``operator``    the input device's z_0, ż_0, z̈_0, f_0 in C_o (§2.4.1)
``l2.obstacles``       ``prim``        obstacle spheres and avoidance constants (WM L2 → WM L1, §2.3)
``op.device``          ``teleop``      key displacements from a person at ``nasrem teleop`` (the live input device);
                       or ``bridge``   ``bridge`` with ``operator.input: remote``: a remote device's (``nasrem teleop
                                       zenoh:<endpoint>``), which the bridge disengages when its client is gone
``cmd.request``        ``l2``          a parameter change asked for at run time (``nasrem set``, a client's set)
``l2.client<k>``      a client        one client's message: a command, a set, the lease (its slot: an
                                       open-file-description lock on the segment, :mod:`nasrem.interfaces.client_slots`)
``l2.reply<k>``       ``l2``          the answer to it: the command's id and status, or the set's request id
``l2.command``         ``l2``          an accepted command, as joint points and durations, for the executor
``td.progress``        ``executor``    which command the plan is in, which are done or aborted
``l2.state``           ``l2``          who holds the command lease, the queue, whether commands are taken
``hist.l2``            ``l2``          ring: every status of every command
``hist.op_device``     ``operator``    ring: each ``op.device`` value the operator took, with its tick
``hist.l2_command``    ``executor``    ring: each ``l2.command`` the executor took, with its tick
``td.ack`` …           the applier     the status returned for each request (§2): ``td.ack`` (executor),
                                       ``wm.ack`` (coordinator), ``op.ack`` (operator), ``l2.ack`` (prim)
``sp.ack``             ``sp``          SP's status for each of World Modeling's requests (``wm.sp_request``, §2.1)
``fault.sensor``       ``supervisor``  sensor faults to inject at the arm's readings (soak tests)
``run.stop``           ``supervisor``  stop the arm on purpose: Ctrl-C, ``nasrem stop [--now]``, teleop's key
``hist.hw``            ``arm``         ring: every servo sample of the plant (true state, applied torque, latency)
``hist.sp``            ``sp``          ring: raw and filtered readings (§1: histories of the sensor readings)
``hist.servo``         ``executor``    ring: every servo cycle's set point, state, torque and mode
=====================  ==============  =======================================================================

The operator process stands in for the operator's console and the master arm (§2.2, §2.4.1), the prim
process for the Level 2 world model (§2.3); both start from the run configuration.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from nasrem.errors import ConfigError
from nasrem.gds.layout import Layout, RecordSpec, RingSpec
from nasrem.interfaces.vocabulary import (
    FORCE_SEGMENT_SIZE,
    MAX_CLIENTS,
    MAX_COMMAND_POINTS,
    MAX_OBSTACLES,
    N_GAUGES,
)

HISTORY_CAPACITY = 1 << 16  # samples: 65 s at 1 kHz
#: Rings of events rather than samples, and their capacity.
#: Input change logs (ring -> the record its consumer logs each new value of): the operator's device
#: (``nasrem teleop``) and Level 2's commands.
INPUT_LOGS = {"hist.op_device": "op.device", "hist.l2_command": "l2.command"}
EVENT_RING_CAPACITY = {"hist.l2": 4096, "hist.op_device": 4096, "hist.l2_command": 4096}
KEY_BYTES = 96
VALUE_BYTES = 256
MESSAGE_BYTES = 200


def _dt(fields: list[tuple[Any, ...]], align: bool = False) -> np.dtype:
    """A record's dtype (packed; ``align``: each field at its natural alignment, for arrays that numpy
    and LAPACK compute into in place)."""
    return np.dtype(fields, align=align)


def _l2_client(n: int) -> np.dtype:
    """A client's message to the Level-2 command interface (``l2.client<k>``): one at a time, each
    answered on ``l2.reply<k>`` before the next is written."""
    return _dt(
        [
            ("seq", "i8"),  # the client's message number (the broker answers each once)
            ("kind", "i4"),  # CommandKind
            ("pid", "i8"),
            ("name", "S32"),  # who the client is (in "rejected: busy (held by <name>)")
            ("take_over", "u1"),  # LEASE: take it from another client
            ("n_points", "i4"),  # MOVE_JOINTS: 1 (the goal); WAYPOINTS: the waypoints
            ("points", "f8", (MAX_COMMAND_POINTS, n)),  # joint positions [rad | m]
            ("durations", "f8", (MAX_COMMAND_POINTS,)),  # WAYPOINTS: each segment's duration [s]
            ("duration_s", "f8"),  # MOVE_*: the move's duration [s] (0: from speed)
            ("speed", "f8"),  # MOVE_*: share of the joints' velocity and acceleration limits (0: default)
            ("T", "f8", (4, 4)),  # MOVE_POSE: the tool pose goal
            ("frame", "S16"),  # MOVE_POSE: "world" (C_z = world) or "tool" (relative to the tool now)
            ("blend", "u1"),  # MOVE_* / WAYPOINTS: pass through the goal if the next motion comes in time
            ("key", f"S{KEY_BYTES}"),  # SET
            ("value", f"S{VALUE_BYTES}"),  # SET: YAML text
        ]
    )


def record_dtypes(dof: int) -> dict[str, np.dtype]:
    """The dtype of every record and ring sample for an N-DOF arm."""
    n = dof
    dts: dict[str, Any] = {
        "hw.sensors": _dt(
            [
                ("tick", "i8"),
                ("sim_time_ns", "i8"),
                ("t_sample_ns", "i8"),  # monotonic clock when the sample was taken
                ("counts", "f8", (n,)),  # motor encoder counts (whole numbers; NaN: a dead channel)
                ("qd", "f8", (n,)),  # [rad/s]
                ("tau", "f8", (n,)),  # [N m] joint torque sensors
                ("gauges", "f8", (N_GAUGES,)),  # wrist strain gauges
                ("sensor_ids", "u4", (3 * n + N_GAUGES,)),
                ("q_true", "f8", (n,)),  # ground truth, for evaluation only (SP and TD never read it)
                ("qd_true", "f8", (n,)),
                ("tau_applied", "f8", (n,)),
                ("cmd_tick", "i8"),  # the sample the applied command was computed from (DRIVE_BRAKING: tick)
                ("drive_state", "u1"),  # DRIVE_* (this module): what the drives applied over the last period
                ("cmd_age_cycles", "i8"),  # servo periods since the newest command's sample (-1: none yet)
            ]
        ),
        "sp.joint_state": _dt(
            [
                ("src_tick", "i8"),
                # The arm's sample number: its plant clock in servo periods (sim_time_ns / period). The
                # tick number jumps when the arm process itself is late; the sample number does not.
                ("sample", "i8"),
                ("t_sample_ns", "i8"),
                ("q", "f8", (n,)),
                ("qd", "f8", (n,)),
                ("tau", "f8", (n,)),
                ("valid", "u1", (n,)),
                ("reject_flags", "u1", (n,)),
                ("sensor_ids", "u4", (3 * n,)),
                ("fault", "u1"),
                ("rejections_total", "i8"),
            ]
        ),
        "sp.wrist": _dt(
            [
                ("src_tick", "i8"),
                ("wrench", "f8", (6,)),  # [N, N m] in the tool frame
                ("valid", "u1"),
                ("window", "i4"),
                ("last_good_tick", "i8"),
            ]
        ),
        "wm.sp_request": _dt(
            [
                ("request_id", "i8"),
                ("start_tick", "i8"),  # start criterion: process readings from this tick on
                ("end_tick", "i8"),  # end criterion (-1: continuous, the default mode)
                ("rate_divider", "i4"),  # update rate: every k-th sample
                ("filter_kind", "i4"),  # 0 none, 1 kalman
                ("position_std_rad", "f8"),  # 0: from the encoder resolution
                ("velocity_std_rad_s", "f8"),
                ("accel_std_rad_s2", "f8"),
                ("max_jump_rad", "f8"),
                ("limit_margin_rad", "f8"),
                ("max_velocity_rad_s", "f8"),
                ("fault_after_cycles", "i4"),
                ("wrist_window", "i4"),
                # the wrist's update rate: every k-th processed reading (1 while TD's law uses the wrench)
                ("wrist_rate_divider", "i4"),
                ("origin", "u1"),  # REQUEST_FROM_*: the run's config, a nasrem set, or TD's feedback
                ("sent", "i4", (3,)),  # requests sent so far, by origin (REQUEST_FROM_* index)
            ]
        ),
        "wm.activation": _dt(
            [
                ("algorithm", "i4"),
                ("cz_kind", "i4"),
                ("active", "u4"),  # SUPPORT_* bits
                ("healthy", "u4"),  # SUPPORT_* bits of supports whose data is fresh
                ("obstacles", "i4"),
                ("op_algorithm", "i4"),  # who gives the set points (OP_ALGORITHMS), from op.params (§2.2)
                ("c_o_kind", "i4"),  # the operator's C_o (CZ_KINDS), from op.params
            ]
        ),
        # aligned: the kinematics support computes T, J, J_inv and N straight into its fields
        "wm.kinematics": _dt(
            align=True,
            fields=[
                ("src_tick", "i8"),
                ("cz_kind", "i4"),
                ("q", "f8", (n,)),  # the joint state the terms were computed at
                ("T", "f8", (4, 4)),  # tool pose in C_z
                ("z_dot", "f8", (6,)),  # [v; ω] in C_z (joint kind: first N of θ̇ where N <= 6)
                ("J", "f8", (6, n)),
                ("J_inv", "f8", (n, 6)),
                ("N", "f8", (n, n)),  # I - J_inv J
                ("manipulability", "f8"),
                ("damping", "f8"),  # λ of the singularity-robust inverse
                ("wrench", "f8", (6,)),  # wrist wrench at the tool point in C_z axes
                ("wrench_valid", "u1"),
            ],
        ),
        "wm.dynamics": _dt(
            [
                ("src_tick", "i8"),
                ("q", "f8", (n,)),
                ("A", "f8", (n, n)),
                ("C", "f8", (n, n)),
                ("g", "f8", (n,)),
                ("friction", "f8", (n,)),
                ("tau_model", "f8", (n,)),
                ("setpoint_tick", "i8"),  # the set point τ_model was computed for
                ("Lambda", "f8", (6, 6)),
                ("mu", "f8", (6,)),
                ("p", "f8", (6,)),
                ("J_bar", "f8", (n, 6)),
                ("N_T", "f8", (n, n)),  # (I - J̄ J)ᵀ
                ("opspace_valid", "u1"),
                ("payload_mass_kg", "f8"),
                ("payload_com_m", "f8", (3,)),
                ("payload_in_model_kg", "f8"),  # the payload mass these terms carry (wm.payload.adapt; 0: none)
            ]
        ),
        "wm.avoidance": _dt(
            [
                ("src_tick", "i8"),
                ("tau_avd", "f8", (n,)),
                ("min_distance_m", "f8"),
                ("closest_link", "i4"),
                ("closest_point", "f8", (3,)),
                ("force", "f8", (3,)),
            ]
        ),
        "td.params": _dt(
            [
                ("algorithm", "i4"),
                ("cz_kind", "i4"),
                ("T_w", "f8", (4, 4)),
                ("T_ee", "f8", (4, 4)),
                ("space", "i4"),  # 0 joint, 1 cartesian trajectory
                ("task_rows", "u1", (6,)),  # the C_z rows [x y z rx ry rz] TD's task holds; the rest is free
            ]
        ),
        "td.setpoint": _dt(
            [
                ("tick", "i8"),
                ("q_d", "f8", (n,)),
                ("qd_d", "f8", (n,)),
                ("qdd_d", "f8", (n,)),
                ("jerk_d", "f8", (n,)),
                ("T_d", "f8", (4, 4)),
                ("xd_d", "f8", (6,)),
                ("xdd_d", "f8", (6,)),
                ("xjerk_d", "f8", (6,)),
                # The plan's own time [s] of this set point: it stops while the executor holds, so it lags
                # the run's tick by the holds (and a restarted executor continues the plan from here).
                ("plan_time_s", "f8"),
                ("plan_rate", "f8"),  # ds/dt: 1 running, 0 held, in between while resuming after a hold
                # TD's law uses the wrist's wrench this tick (a force task from its approach to its
                # retract, force reflection): World Modeling asks SP for every wrist reading (§2.1)
                ("wrench_in_loop", "u1"),
            ]
        ),
        "td.command": _dt(
            [
                ("tick", "i8"),
                ("src_tick", "i8"),  # the sensor sample this torque was computed from
                ("t_sample_ns", "i8"),  # that sample's time (for the sensor-to-torque latency)
                ("tau", "f8", (n,)),  # τ_act [N m]
                ("mode", "u1"),
                ("hold_reason", "u1"),
                ("overload", "u1"),  # OVERLOAD_* bits of the latency supervisor in force (0: healthy)
                ("algorithm", "i4"),
            ]
        ),
        "op.params": _dt(
            [
                ("c_o_kind", "i4"),
                ("op_algorithm", "i4"),
                ("T_w", "f8", (4, 4)),
                ("T_ee", "f8", (4, 4)),
                ("R_o", "f8", (6, 6)),  # selection of the C_o directions the operator commands
                ("shared_weight", "f8"),  # shared control: the operator's weight against the planner's
                ("keyboard_step", "f8"),  # operator.keyboard_step: a key press's displacement [m | rad]
            ]
        ),
        "op.setpoint": _dt(
            [
                ("tick", "i8"),
                ("kind", "i4"),  # C_o kind (CZ_KINDS)
                ("q_0", "f8", (n,)),  # joint C_o: z_0 = θ_0
                ("qd_0", "f8", (n,)),
                ("qdd_0", "f8", (n,)),
                ("T_0", "f8", (4, 4)),  # Cartesian C_o: z_0 as a pose in C_o
                ("xd_0", "f8", (6,)),  # ż_0 [v; ω]
                ("xdd_0", "f8", (6,)),
                ("f_0", "f8", (6,)),  # desired wrench [f; m]
                ("active", "u1"),  # the device is engaged (a person or the script drives it)
            ]
        ),
        "op.device": _dt(
            [
                ("seq", "i8"),
                ("offset", "f8", (6,)),  # key displacements from the initial pose in C_o [m, rad]
                ("press_n", "f8"),  # the press force asked for along td.force.direction (hybrid_force) [N]
                ("engaged", "u1"),
            ]
        ),
        "cmd.request": _dt(
            [
                ("request_id", "i8"),
                ("key", f"S{KEY_BYTES}"),
                ("value", f"S{VALUE_BYTES}"),  # YAML text
                ("pid", "i8"),
            ]
        ),
        **{
            f"{who}.ack": _dt(
                [("request_id", "i8"), ("status", "i4"), ("message", f"S{MESSAGE_BYTES}"), ("tick", "i8")]
            )
            for who in ("td", "wm", "op", "l2", "sp")
        },
        "l2.obstacles": _dt(
            [
                ("count", "i4"),
                ("center", "f8", (MAX_OBSTACLES, 3)),  # [m] world frame
                ("radius", "f8", (MAX_OBSTACLES,)),  # [m]
                ("eta", "f8", (MAX_OBSTACLES,)),
                ("rho0", "f8", (MAX_OBSTACLES,)),  # [m] distance of influence
            ]
        ),
        # The Level-2 command interface (nasrem.l2): one slot per client process, its answers, the
        # commands the executor takes, its progress, the lease, and every status event.
        **{f"l2.client{k}": _l2_client(n) for k in range(MAX_CLIENTS)},
        **{
            f"l2.reply{k}": _dt(
                [
                    ("seq", "i8"),  # the client message this answers
                    ("command_id", "i8"),  # the id given to a command (0: none)
                    ("status", "i4"),  # CommandStatus
                    ("request_id", "i8"),  # a set: its cmd.request id (its owner answers on ack_record)
                    ("ack_record", "S16"),
                    ("message", f"S{MESSAGE_BYTES}"),
                ]
            )
            for k in range(MAX_CLIENTS)
        },
        "l2.command": _dt(
            [
                ("command_id", "i8"),
                ("kind", "i4"),  # CommandKind: MOVE_* / WAYPOINTS carry points; HOLD, RESUME, ABORT none
                ("n_points", "i4"),  # points[0] is where the plan will be when the command starts
                ("points", "f8", (MAX_COMMAND_POINTS, n)),  # joint positions [rad | m]
                ("durations", "f8", (MAX_COMMAND_POINTS,)),  # [s] of each segment (n_points - 1)
                ("blend_in", "u1"),  # may join the command before without a stop (the joined path was checked)
                # a Cartesian plan's MOVE_POSE: the straight line from T_start to T_goal (C_z) in duration_s;
                # FORCE: a force segment from T_start (where the plan ends), its td.force values packed
                ("T_start", "f8", (4, 4)),
                ("T_goal", "f8", (4, 4)),
                ("duration_s", "f8"),
                ("force", "f8", (FORCE_SEGMENT_SIZE,)),
            ]
        ),
        "td.progress": _dt(
            [
                ("tick", "i8"),
                ("seen_id", "i8"),  # the newest l2.command the executor has processed (any kind)
                ("taken_id", "i8"),  # the newest motion command the executor took into its plan
                ("active_id", "i8"),  # the command the plan is in (0: none)
                ("done_id", "i8"),  # the newest command that reached its goal
                ("done_error", "f8"),  # its largest joint error at the goal [rad | m]
                ("aborted_to", "i8"),  # every taken command up to this id and not done is aborted
                ("rejected_id", "i8"),  # the newest command the executor refused
                ("rejected_reason", "i4"),  # why (REFUSED_*: its start had moved, or a force segment's law)
                ("failed_id", "i8"),  # the newest force segment that ended on a safety event
                ("failed_reason", "i4"),  # its HoldReason
                ("latched", "u1"),  # that event holds the arm for good (force limit, wrist fault)
                ("held", "u1"),  # a commanded hold is in force
                ("plan_end_q", "f8", (n,)),  # a joint plan: where it ends once every taken command is done
                ("plan_end_T", "f8", (4, 4)),  # a Cartesian plan: the same, the tool pose in C_z
                ("plan_end_s", "f8"),  # the plan time of that end [s]
                ("plan_time_s", "f8"),
            ]
        ),
        "l2.state": _dt(
            [
                ("lease_slot", "i4"),  # the slot holding the command lease (NO_SLOT: none)
                ("lease_name", "S32"),
                ("lease_pid", "i8"),
                ("last_id", "i8"),  # the newest command id given
                ("queued", "i4"),  # accepted commands not yet taken by the executor
                ("accepting", "u1"),  # the run takes motion commands (autonomous or shared, a joint plan)
                ("why_not", f"S{MESSAGE_BYTES}"),  # why it does not
            ]
        ),
        "replay.control": _dt(
            [
                ("allowed_tick", "i8"),  # nasrem replay --step: the replay source publishes ticks up to this one
            ]
        ),
        "run.stop": _dt(
            [
                ("kind", "u1"),  # STOP_* of nasrem.interfaces.vocabulary
                ("source", "S48"),  # who asked: "Ctrl-C (SIGINT)", "nasrem stop", ...
            ]
        ),
        "fault.sensor": _dt(
            [
                ("fault_id", "i8"),
                ("kind", "i4"),  # FAULT_* below
                ("joint", "i4"),  # 0-based joint index (position channels)
                ("value", "f8"),  # spike size [rad]
                ("start_tick", "i8"),
                ("end_tick", "i8"),  # last tick affected (inclusive)
            ]
        ),
        # every hw.sensors sample as published (a run's recording reads it: nasrem.replay)
        "hist.sensors": None,
        "hist.hw": _dt(
            [
                ("tick", "i8"),
                ("sim_time_ns", "i8"),
                ("t_sample_ns", "i8"),
                ("q_true", "f8", (n,)),
                ("qd_true", "f8", (n,)),
                ("tau_applied", "f8", (n,)),
                ("qd_meas", "f8", (n,)),
                ("tau_meas", "f8", (n,)),
                ("wrench_true", "f8", (6,)),
                # MuJoCo's contact solution: the tool tip's force on the environment, world frame [N], and
                # its deepest penetration [m] (evaluation only; zero without contact or environment)
                ("contact_force", "f8", (3,)),
                ("contact_depth_m", "f8"),
                ("cmd_tick", "i8"),
                ("latency_ns", "i8"),  # sensor-to-torque for the command applied in this tick (-1: none new)
                ("saturated", "u1"),
                ("drive_state", "u1"),  # DRIVE_* (this module), as in hw.sensors
            ]
        ),
        "hist.sp": _dt(
            [
                ("tick", "i8"),
                ("q_raw", "f8", (n,)),
                ("q", "f8", (n,)),
                ("qd", "f8", (n,)),
                ("valid", "u1", (n,)),
                ("wrench", "f8", (6,)),
                ("wrist_valid", "u1"),
                ("wrist_tick", "i8"),  # the sample of the wrench's newest wrist reading (its update rate)
            ]
        ),
        # every status of every command (the broker's events): accepted, active, done, aborted, rejected
        "hist.l2": _dt(
            [
                ("tick", "i8"),
                ("command_id", "i8"),
                ("slot", "i4"),
                ("kind", "i4"),  # CommandKind
                ("status", "i4"),  # CommandStatus
                ("message", f"S{MESSAGE_BYTES}"),
            ]
        ),
        "hist.servo": _dt(
            [
                ("tick", "i8"),
                ("src_tick", "i8"),
                ("q_d", "f8", (n,)),
                ("qd_d", "f8", (n,)),
                ("q", "f8", (n,)),
                ("qd", "f8", (n,)),
                ("tau", "f8", (n,)),
                ("tau_demand", "f8", (n,)),
                ("tau_avd", "f8", (n,)),
                ("mode", "u1"),
                ("hold_reason", "u1"),
                ("overload", "u1"),  # OVERLOAD_* bits in force
                ("command_age_ns", "i8"),  # the sample's age when its command was published [ns]
                ("state_age_ns", "i8"),  # its age when the executor judged it (its law's margin) [ns]
                ("x_d", "f8", (3,)),  # desired tool position in C_z [m]
                ("x", "f8", (3,)),  # tool position in C_z [m]
                ("e_x", "f8", (6,)),
                ("f_d", "f8", (6,)),  # force set point: the tool's wrench on the environment, C_z axes [N, N m]
                ("wrench", "f8", (6,)),  # the measured one (wm.kinematics; NaN: not valid)
                ("force_phase", "u1"),  # ForcePhase of the force task (0: none)
                ("dynamics_age_ticks", "i8"),
                ("kinematics_age_ticks", "i8"),
                ("manipulability", "f8"),
                ("damping", "f8"),
            ]
        ),
    }
    dts["hist.sensors"] = dts["hw.sensors"]
    # The inputs from outside the node set as their consumer took them, at the tick it did (a change log:
    # latest-value records lose what comes between two samples; a recording replays these).
    for ring, record in INPUT_LOGS.items():
        dts[ring] = _dt([("tick", "i8"), ("value", dts[record])])
    return dts


#: The records written from outside the node set: ``nasrem set`` (cli), ``nasrem teleop``, and the
#: soak's fault injection and the stop requests (the supervisor). Every other record's writer is the
#: node that declares it among its outputs (:meth:`nasrem.runtime.node.Node.declare`). ``op.device``'s
#: writer depends on where the input device is (:func:`external_writers`).
EXTERNAL_WRITERS = {
    **{f"l2.client{k}": "client" for k in range(MAX_CLIENTS)},
    "op.device": "teleop",
    "fault.sensor": "supervisor",
    "run.stop": "supervisor",
    "replay.control": "supervisor",
}

#: ``operator.input`` -> the one writer of ``op.device``: ``nasrem teleop`` on the run's host, or, for a
#: remote input device (``nasrem teleop zenoh:<endpoint>`` on another host), the run's Zenoh bridge,
#: which relays the device's values and disengages it when its client is gone (:mod:`nasrem.bridge.device`).
DEVICE_WRITERS = {"scripted": "teleop", "keyboard": "teleop", "remote": "bridge"}


def external_writers(device_input: str) -> dict[str, str]:
    """The records written from outside the node set, with ``op.device``'s writer for ``operator.input``
    = ``device_input``."""
    return {**EXTERNAL_WRITERS, "op.device": DEVICE_WRITERS[device_input]}


def build_layout(dof: int, writers: Mapping[str, str], extra_records: list[RecordSpec] | None = None) -> Layout:
    """The node set's layout for an N-DOF arm, each record with its one writer (``writers``: record ->
    process), plus e.g. the runtime's per-node stats records. Raises :class:`ConfigError` for a record
    nobody declared writing, or a declared output that is not a record of the vocabulary."""
    dts = record_dtypes(dof)
    missing = sorted(set(dts) - set(writers))
    if missing:
        raise ConfigError("ports.outputs", f"no process declares writing {', '.join(missing)}")
    unknown = sorted(set(writers) - set(dts))
    if unknown:
        raise ConfigError("ports.outputs", f"{', '.join(unknown)}: not records of nasrem.interfaces.records")
    records = [RecordSpec(name, dts[name], writers[name]) for name in dts if not name.startswith("hist.")]
    rings = [
        RingSpec(name, dts[name], EVENT_RING_CAPACITY.get(name, HISTORY_CAPACITY), writers[name])
        for name in dts
        if name.startswith("hist.")
    ]
    return Layout(records=records + list(extra_records or []), rings=rings)
