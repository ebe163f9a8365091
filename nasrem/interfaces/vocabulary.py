"""Every enum and bit set on the wire: what a record's integer fields mean.

The records of :mod:`nasrem.interfaces.records` carry modes, reasons, kinds and bit sets as integers;
this module says what each value means, for every writer and reader alike (a viewer, a bridge or a
replay reads them without importing a controller). It depends on nothing of the project.
"""

from __future__ import annotations

from enum import IntEnum

N_GAUGES = 8
MAX_OBSTACLES = 8

#: Names of the processes of the node set, in start order.
NODE_NAMES = ("l2", "operator", "prim", "arm", "sp", "coordinator", "kinematics", "dynamics", "avoidance", "executor")

# wm.activation bits: the support computations of fig. 5.
SUPPORT_KINEMATICS = 1 << 0
SUPPORT_INVERSE = 1 << 1
SUPPORT_DYNAMICS = 1 << 2
SUPPORT_OPSPACE = 1 << 3
SUPPORT_TAU_MODEL = 1 << 4
SUPPORT_AVOIDANCE = 1 << 5
SUPPORT_PAYLOAD = 1 << 6
SUPPORT_NAMES = {
    SUPPORT_KINEMATICS: "kinematics",
    SUPPORT_INVERSE: "inverse",
    SUPPORT_DYNAMICS: "dynamics",
    SUPPORT_OPSPACE: "operational_space",
    SUPPORT_TAU_MODEL: "tau_model",
    SUPPORT_AVOIDANCE: "avoidance",
    SUPPORT_PAYLOAD: "payload",
}
#: The support computations each servo algorithm needs (wm.activation's bits for it).
SUPPORTS_OF = {
    "pd": SUPPORT_KINEMATICS | SUPPORT_DYNAMICS,
    "pd_gravity": SUPPORT_KINEMATICS | SUPPORT_DYNAMICS,
    "computed_torque": SUPPORT_KINEMATICS | SUPPORT_DYNAMICS,
    "feedforward": SUPPORT_KINEMATICS | SUPPORT_DYNAMICS | SUPPORT_TAU_MODEL,
    "operational_space": SUPPORT_KINEMATICS | SUPPORT_INVERSE | SUPPORT_DYNAMICS | SUPPORT_OPSPACE,
    "resolved_rate": SUPPORT_KINEMATICS | SUPPORT_INVERSE | SUPPORT_DYNAMICS,
    "hybrid_force": SUPPORT_KINEMATICS | SUPPORT_INVERSE | SUPPORT_DYNAMICS | SUPPORT_OPSPACE,
}


def supports_for(algorithm: str, obstacles: int) -> int:
    """The SUPPORT_* bits the algorithm needs (plus avoidance when there are obstacles)."""
    return SUPPORTS_OF[algorithm] | (SUPPORT_AVOIDANCE if obstacles > 0 else 0)


# fault.sensor kinds
FAULT_NONE = 0
FAULT_NAN = 1  # the joint's position and velocity channels read NaN
FAULT_SPIKE = 2  # the joint's position reads `value` rad off
FAULT_DROPOUT = 3  # the wrist gauges read NaN
FAULT_GAUGE = 4  # one wrist gauge (index in `joint`) reads `value` [gauge units] off: a faulty gauge
FAULT_KINDS = {"sensor-nan": FAULT_NAN, "sensor-spike": FAULT_SPIKE, "sensor-dropout": FAULT_DROPOUT}

# hw.sensors drive_state: what the drives applied (the simulated arm's command watchdog).
DRIVE_OFF = 0  # no command yet: the drives are not enabled, zero torque
DRIVE_ON = 1  # applying the newest command (computed from a sample <= plant.command_timeout_cycles old)
DRIVE_BRAKING = 2  # the newest command is older: damping-only brake torque (the arm's own command)
DRIVE_STATES = {DRIVE_OFF: "off", DRIVE_ON: "on", DRIVE_BRAKING: "braking"}

CZ_KINDS = {"joint": 0, "end_effector": 1, "world": 2}
CZ_NAMES = {v: k for k, v in CZ_KINDS.items()}
OP_ALGORITHMS = {"autonomous": 0, "teleoperation": 1, "shared": 2}

ALGORITHM_IDS = {
    "pd": 0,
    "pd_gravity": 1,
    "computed_torque": 2,
    "feedforward": 3,
    "operational_space": 4,
    "resolved_rate": 5,
    "hybrid_force": 6,
}
ALGORITHM_NAMES = {v: k for k, v in ALGORITHM_IDS.items()}
#: The servo algorithms whose control law reads the kinematics support's outputs (T, J, J_inv, N in C_z).
CARTESIAN_ALGORITHMS = frozenset({"operational_space", "resolved_rate", "hybrid_force"})
#: The servo algorithms that control force in some directions (they read the wrench in C_z, ``wm.kinematics``).
FORCE_ALGORITHMS = frozenset({"hybrid_force"})


def uses_kinematics(algorithm: str, cartesian_plan: bool) -> bool:
    """Whether the executor's command depends on the kinematics support (``wm.kinematics``).

    It does for a Cartesian law (:data:`CARTESIAN_ALGORITHMS`) and for a Cartesian plan whatever the law
    (friction at the planned joint rate J_inv ẋ_d, the resume's pose offset and measured twist J θ̇, a
    Cartesian operator set point blended into T_d). A joint-space law on a joint-space plan (pd,
    pd_gravity, computed_torque, feedforward; an operator's set point then comes in joint space too)
    reads only SP's θ, θ̇ and the dynamics terms: the kinematics record only feeds ``hist.servo`` (x,
    manipulability), so its age is no reason to hold.
    """
    return cartesian_plan or algorithm in CARTESIAN_ALGORITHMS


class Mode(IntEnum):
    """What the executor is doing this cycle."""

    STARTING = 0
    RUNNING = 1
    HOLD = 2


class HoldReason(IntEnum):
    """Why the executor holds (0: it does not)."""

    NONE = 0
    STALE_STATE = 1
    STALE_KINEMATICS = 2
    STALE_DYNAMICS = 3
    SENSOR_FAULT = 4
    NO_DATA = 5
    OVERLOAD = 6  # the servo chain is starved (td.command's overload bits say how): nasrem.td.overload
    STOPPED = 7  # stopped on purpose (run.stop): held until the processes exit
    # Force control's safety events (nasrem.td.force_task): the force task is aborted and the arm held.
    FORCE_LIMIT = 8  # the wrench on the tool beyond td.force.limit_n
    CONTACT_LOST = 9  # the force along the force direction fell away, or the tool moved on past the contact
    WRIST_FAULT = 10  # no valid wrench from the wrist in a force-controlled phase
    NO_CONTACT = 11  # the approach found no surface within td.force.approach_max_travel_m


#: Holds in which a Cartesian law keeps the pose where it stopped (position control, zero velocity) instead
#: of the gravity-and-damping hold: the tool lost its surface, or found none, and must not coast on.
POSITION_HOLDS = frozenset({HoldReason.CONTACT_LOST, HoldReason.NO_CONTACT})


class ForcePhase(IntEnum):
    """Where the force task of ``hybrid_force`` is (``hist.servo.force_phase``)."""

    NONE = 0  # the position plan before the force task (or no force task)
    APPROACH = 1  # moving along the force direction in position control until the wrench says contact
    PRESS = 2  # force control along the force direction: the set point ramps up, then holds
    SLIDE = 3  # pressing while the position set point moves across the surface
    RELEASE = 4  # the force set point ramps down
    RETRACT = 5  # position control again, away from the surface
    DONE = 6  # holding the retracted pose in position control
    ABORTED = 7  # a safety event ended the force task (the hold reason says which)


#: Phases in which the force direction is force-controlled.
FORCE_CONTROLLED_PHASES = frozenset({ForcePhase.PRESS, ForcePhase.SLIDE, ForcePhase.RELEASE})

#: Phases in which the force task reads the wrench (contact, the force law, its safety checks).
WRENCH_PHASES = frozenset(
    {ForcePhase.APPROACH, ForcePhase.PRESS, ForcePhase.SLIDE, ForcePhase.RELEASE, ForcePhase.RETRACT}
)


# run.stop kinds: how the supervisor asks the executor to stop the arm.
STOP_NONE = 0
STOP_CONTROLLED = 1  # decelerate along the plan within its own peak acceleration, then hold
STOP_NOW = 2  # hold at once (gravity compensation with damping: the arm brakes within its torque limits)


# wm.sp_request origin: what made World Modeling send SP this request (§2.1).
REQUEST_FROM_CONFIG = 0  # the run's configuration (sp.*), at start
REQUEST_FROM_SET = 1  # a nasrem set sp.*
# Task Decomposition's feedback: its plan still or moving again (sp.retune), the wrench in or out of its loop
REQUEST_FROM_FEEDBACK = 2
REQUEST_ORIGINS = {REQUEST_FROM_CONFIG: "config", REQUEST_FROM_SET: "set", REQUEST_FROM_FEEDBACK: "td_feedback"}


# td.command / hist.servo overload bits: what the latency supervisor found exceeded.
OVERLOAD_MISS_RATE = 1 << 0  # samples without a command in time, over the window
OVERLOAD_CONSECUTIVE = 1 << 1  # samples in a row without a command in time
OVERLOAD_STATE_AGE = 1 << 2  # a command was to be computed from a state older than the law allows
OVERLOAD_NAMES = {
    OVERLOAD_MISS_RATE: "miss_rate",
    OVERLOAD_CONSECUTIVE: "consecutive_misses",
    OVERLOAD_STATE_AGE: "state_age",
}


def overload_causes(bits: int) -> list[str]:
    """The names of the OVERLOAD_* bits set in ``bits``."""
    return [name for bit, name in OVERLOAD_NAMES.items() if bits & bit]


# The Level-2 command interface (nasrem.l2): client slots, commands and their statuses.
MAX_CLIENTS = 4  # l2.client<k> / l2.reply<k> slots: processes that may command the arm at once
MAX_COMMAND_POINTS = 64  # joint points of one accepted command (its start included)
NO_SLOT = -1
# td.progress held: what the plan clock does for Level 2
HELD_NONE = 0
HELD_HOLD = 1  # a commanded hold: decelerated to rest on the path, the law holding there
HELD_ABORTING = 2  # an abort: decelerating, then every taken command is dropped


class CommandKind(IntEnum):
    """What a client asks for on its slot (``l2.client<k>.kind``)."""

    NONE = 0
    MOVE_JOINTS = 1  # to a joint goal in a duration or at a speed
    MOVE_POSE = 2  # to a tool pose (4x4) in a named frame, along the straight line
    WAYPOINTS = 3  # through joint waypoints, each with its segment duration
    HOLD = 4  # decelerate along the path and stand still (the command stays active)
    RESUME = 5  # go on after a hold
    ABORT = 6  # decelerate, then drop the active and every queued command
    SET = 7  # a parameter change (nasrem set): forwarded to cmd.request, answered by the key's owner
    LEASE = 8  # take the command lease (``take_over``: from another client)
    RELEASE = 9  # give the lease back
    FORCE = 10  # a force segment from where the plan ends: approach, press, slide, release, retract


#: The ``td.force`` keys a Level-2 force segment may set (``l2.command.force``, in this order); the
#: others (``limit_n``, ``max_pause_s``, the contact-lost rule) are the run's safety limits and stay.
FORCE_SEGMENT_KEYS = (
    "direction",
    "set_point_n",
    "approach_speed_m_s",
    "approach_max_travel_m",
    "contact_n",
    "ramp_s",
    "press_s",
    "slide_m",
    "slide_s",
    "release_s",
    "retract_m",
    "retract_s",
)
#: The values of FORCE_SEGMENT_KEYS in one float vector (direction and slide_m are three each).
FORCE_SEGMENT_SIZE = 16
#: Why the executor refused a command it was sent (``td.progress.rejected_reason``).
REFUSED_START_MOVED = 0  # the plan's end moved since it was validated (an abort)
REFUSED_NOT_HYBRID_FORCE = 1  # a force segment while the law is not hybrid_force (switched at run time)


class CommandStatus(IntEnum):
    """A command's status (``hist.l2`` events, ``l2.reply``): §2, every request receives a status."""

    NONE = 0
    ACCEPTED = 1  # validated and queued
    ACTIVE = 2  # the executor's plan is in it
    DONE = 3  # the plan reached its goal
    ABORTED = 4  # stopped before its goal (abort, a controlled stop, a client's abort)
    REJECTED = 5  # refused, never applied (the message says why)
    OK = 6  # a hold, resume, lease or release was carried out; a set was forwarded


STATUS_NAMES = {s: s.name.lower() for s in CommandStatus}
#: The commands that go into the executor's plan (a client's motions and force segments).
PLAN_COMMANDS = frozenset({CommandKind.MOVE_JOINTS, CommandKind.MOVE_POSE, CommandKind.WAYPOINTS, CommandKind.FORCE})
#: The statuses after which a command's status does not change any more.
FINAL_STATUSES = frozenset({CommandStatus.DONE, CommandStatus.ABORTED, CommandStatus.REJECTED, CommandStatus.OK})
#: The frames a MOVE_POSE goal may be given in (``l2.client.frame``).
POSE_FRAMES = ("world", "tool")
