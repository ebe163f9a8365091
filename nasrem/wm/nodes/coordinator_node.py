"""The WM coordinator (§4, fig. 5): activates the support computations the servo algorithm needs.

It reads Task Decomposition's algorithm parameters (``td.params``: Servo_algorithm, C_z) and the
operator's (``op.params``: C_o and Op_algorithm, §2.2, reported in ``wm.activation``), activates exactly
the support computations that algorithm needs and deactivates the rest (``wm.activation``), sends
Sensory Processing its requests (``wm.sp_request``, §2.1), and monitors the support processes: a
support whose record is older than ``wm.stale_after_periods`` of its periods is reported unhealthy.
With ``sp.retune`` it also changes SP's filter from TD's feedback (:mod:`nasrem.wm.sp_retune`).

Which support serves which algorithm:

==================  ====================================================================
algorithm           supports
==================  ====================================================================
pd                  kinematics (j), dynamics (g only feeds the safe hold)
pd_gravity          kinematics (j), dynamics
computed_torque     kinematics (j), dynamics
feedforward         kinematics (j), dynamics, τ_model
operational_space   kinematics, inverse, dynamics, operational space
resolved_rate       kinematics, inverse, dynamics
(any, obstacles)    + avoidance
==================  ====================================================================

(j) On a joint-space plan these laws do not use the kinematics (:func:`nasrem.td.executor.uses_kinematics`):
the support stays active for ``hist.servo`` (x, manipulability), but the executor does not hold on
its age, so ``wm.activation`` turns ``STALE`` for an unhealthy kinematics support only where the
executor's command depends on it (the ``healthy`` bits still say which supports are fresh).
"""

from __future__ import annotations

from typing import Any

from nasrem.config.nodes import CoordinatorNodeConfig
from nasrem.config.sections import SPConfig, run_sections
from nasrem.errors import ConfigError
from nasrem.gds.status import Status
from nasrem.gds.views import LatestValue
from nasrem.interfaces.vocabulary import (
    ALGORITHM_IDS,
    ALGORITHM_NAMES,
    REQUEST_FROM_CONFIG,
    REQUEST_FROM_FEEDBACK,
    REQUEST_FROM_SET,
    SUPPORT_AVOIDANCE,
    SUPPORT_DYNAMICS,
    SUPPORT_KINEMATICS,
    supports_for,
    uses_kinematics,
)
from nasrem.requests import RequestInbox, revalidate
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input
from nasrem.wm.sp_retune import FilterRetune

#: SP answers a request within a servo cycle or two; without an answer in this long the set is refused.
SP_ACK_TIMEOUT_S = 1.0


def sp_request_from_config(
    req: Any,
    sp: SPConfig,
    rate_hz: float,
    request_id: int,
    origin: int = REQUEST_FROM_CONFIG,
    quiet: bool = False,
    wrench_in_loop: bool = False,
) -> None:
    """Fill a ``wm.sp_request`` value from ``sp.*`` at servo rate ``rate_hz`` [Hz]: start and end criteria
    (run time [s] in servo ticks; no end: continuous), the update rate, the filter and the comparators;
    ``quiet``: the filter's process noise at rest (``sp.retune.still_accel_std_rad_s2``);
    ``wrench_in_loop``: TD's law uses the wrench, so every wrist reading (else
    ``sp.request.wrist_rate_divider``). ``origin`` (REQUEST_FROM_*) says why it is sent, and is counted
    in ``sent``."""
    f, c, when = sp.filter, sp.comparator, sp.request
    req["origin"] = origin
    req["sent"][origin] += 1
    req["request_id"] = request_id
    req["start_tick"] = round(when.start_s * rate_hz)
    req["end_tick"] = -1 if when.end_s is None else round(when.end_s * rate_hz)
    req["rate_divider"] = when.rate_divider
    req["filter_kind"] = 1 if f.kind == "kalman" else 0
    req["position_std_rad"] = f.position_std_rad or 0.0
    req["velocity_std_rad_s"] = f.velocity_std_rad_s
    req["accel_std_rad_s2"] = sp.retune.still_accel_std_rad_s2 if quiet else f.accel_std_rad_s2
    req["max_jump_rad"] = c.max_jump_rad
    req["limit_margin_rad"] = c.limit_margin_rad
    req["max_velocity_rad_s"] = c.max_velocity_rad_s
    req["fault_after_cycles"] = c.fault_after_cycles
    req["wrist_window"] = sp.wrist.window
    req["wrist_rate_divider"] = 1 if wrench_in_loop else when.wrist_rate_divider


class CoordinatorNode(Node):
    name = "coordinator"
    Config = CoordinatorNodeConfig

    @classmethod
    def declare(cls, config: CoordinatorNodeConfig) -> Ports:
        """It monitors the supports at its own tick (not ahead of them) and follows TD's parameters and
        Level 2's obstacles of that tick; ``nasrem set sp.*`` requests come from outside. With
        ``sp.retune`` it also reads TD's set point and SP's joint state of its tick, and with a wrist rate
        divider TD's set point (TD's feedback)."""
        feedback = []
        if config.sp.retune.enabled or config.sp.request.wrist_rate_divider > 1:
            feedback.append(Input("td.setpoint", 0))
        if config.sp.retune.enabled:
            feedback.append(Input("sp.joint_state", 0))
        return Ports(
            inputs=[
                *feedback,
                Input("wm.kinematics", 0),
                Input("wm.dynamics", 0),
                Input("wm.avoidance", 0),
                Input("td.params", 0),
                Input("l2.obstacles", 0),
                Input("sp.ack", 1, holds_back=False),  # (SP never waits for the coordinator)
                Input("op.params", 1, holds_back=False),  # the operator's C_o and Op_algorithm (§2.2)
            ],
            watches=["cmd.request"],
            outputs=["wm.activation", "wm.sp_request", "wm.ack"],
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: CoordinatorNodeConfig = ctx.config
        self.rate_hz = cfg.servo.rate_hz
        self.params = LatestValue(ctx.reader("td.params"))
        self.operator = LatestValue(ctx.reader("op.params"))
        self.obstacles = LatestValue(ctx.reader("l2.obstacles"))
        self.out = ctx.writer("wm.activation")
        self.request = ctx.writer("wm.sp_request")
        sp_request_from_config(self.request.value, cfg.sp, self.rate_hz, 1)
        self.request.publish(-1, Status.OK)
        self.sp_ack = LatestValue(ctx.reader("sp.ack"))
        # A nasrem set sp.* waiting for SP's acknowledgement: (request id, key, value, the run document
        # it makes and its sp section, SP request id, the tick by which SP must have answered).
        self.pending: tuple[int, str, Any, dict[str, Any], SPConfig, int, int] | None = None
        self.ack_within_ticks = round(SP_ACK_TIMEOUT_S * self.rate_hz)
        # Ages in base ticks (every record carries its producer's tick): the same test in real time and
        # in lockstep, where wall-clock ages mean nothing.
        stale = cfg.wm.stale_after_periods
        dyn_ticks = cfg.wm.dynamics.period_s / cfg.servo.period_s
        self.watch = [
            (SUPPORT_KINEMATICS, ctx.reader("wm.kinematics"), stale + self.period_ticks(ctx)),
            (SUPPORT_DYNAMICS, ctx.reader("wm.dynamics"), stale * dyn_ticks + self.period_ticks(ctx)),
            (SUPPORT_AVOIDANCE, ctx.reader("wm.avoidance"), stale * dyn_ticks + self.period_ticks(ctx)),
        ]
        self.algorithm = cfg.td.servo_algorithm
        self.cartesian_plan = cfg.td.cartesian_plan
        self.n_obstacles = len(cfg.obstacles)
        self.inbox = RequestInbox(ctx, "wm.ack", cfg.document)
        self.request_id = 1
        self.sp = cfg.sp  # the sp section in force (what SP acknowledged)
        # TD's feedback: whether the quieter filter (sp.retune) and every wrist reading (TD's law uses
        # the wrench) were last asked for.
        self.retune: FilterRetune | None = None
        self.quiet = False
        self.wrench_in_loop = False
        self.follows_wrench = cfg.sp.request.wrist_rate_divider > 1  # fixed for a run: it is an input
        if cfg.sp.retune.enabled:
            self.retune = FilterRetune(cfg.sp.retune, self.rate_hz)
            self.feedback_joints = LatestValue(ctx.reader("sp.joint_state"))
        if cfg.sp.retune.enabled or self.follows_wrench:
            self.feedback_setpoint = LatestValue(ctx.reader("td.setpoint"))
        self._publish(-1)

    @staticmethod
    def period_ticks(ctx: NodeContext) -> int:
        """The coordinator's own period in base ticks (a support may have published just after it ran)."""
        return max(1, ctx.schedule.period_ns // ctx.clock.base_period_ns)

    def _publish(self, tick: int) -> None:
        v = self.out.value
        active = supports_for(self.algorithm, self.n_obstacles)
        healthy = 0
        if tick >= 0:
            for bit, reader, max_age_ticks in self.watch:
                if reader.seq() and tick - reader.cycle() <= max_age_ticks:
                    healthy |= bit
        v["algorithm"] = ALGORITHM_IDS[self.algorithm]
        v["active"] = active
        v["healthy"] = healthy
        v["obstacles"] = self.n_obstacles
        # The executor holds on stale kinematics only where its command uses them: say STALE for the same.
        needed = SUPPORT_KINEMATICS if uses_kinematics(self.algorithm, self.cartesian_plan) else 0
        unhealthy = active & needed & ~healthy
        self.out.publish(tick, Status.STALE if (tick >= 0 and unhealthy) else Status.OK)

    def _serve_request(self, tick: int) -> None:
        """A run-time change of SP's parameters (``nasrem set sp.filter.accel_std_rad_s2=100``): validate
        it, send SP the new request, and answer on ``wm.ack`` once SP has acknowledged it on ``sp.ack``
        (§2: each request receives a status report; its status is SP's), or after ``SP_ACK_TIMEOUT_S``
        without one. One at a time: the next is read once this one is answered."""
        if self.pending is not None:
            rid, key, value, new, sp, sp_id, by_tick = self.pending
            self.sp_ack.poll()
            ack = self.sp_ack.value
            if self.sp_ack.published and int(ack["request_id"]) == sp_id:
                self.pending = None
                status = int(ack["status"])
                said = bytes(ack["message"]).decode("utf-8", "replace")
                if status == Status.OK:
                    self.inbox.document, self.sp = new, sp
                    message = f"{key} = {value!r} applied by SP at tick {int(ack['tick'])} (request {sp_id})"
                else:
                    message = f"{key} = {value!r} refused by SP: {said}"
                self.inbox.answer(rid, status, message, tick)
            elif tick > by_tick:
                self.pending = None
                self.inbox.answer(
                    rid, Status.ERROR, f"SP did not acknowledge request {sp_id} in {SP_ACK_TIMEOUT_S} s", tick
                )
            return
        req = self.inbox.poll()
        if req is None:
            return
        rid, key, value = req
        try:
            new = revalidate(self.inbox.document, key, value)
            sp = run_sections(new).sp
        except ConfigError as exc:
            self.inbox.answer(rid, Status.ERROR, str(exc), tick)
            return
        if key.startswith("sp.retune"):  # World Modeling's own parameters: applied here
            self._retune_set(rid, key, value, new, sp, tick)
            return
        if (sp.request.wrist_rate_divider > 1) != self.follows_wrench:
            why = "whether sp.request.wrist_rate_divider is 1 is fixed for a run; restart it"
            self.inbox.answer(rid, Status.ERROR, f"{key}: {why}", tick)
            return
        # sp.filter as configured (not quiet): TD's feedback may quieten it again once SP has answered
        self._send_request(sp, REQUEST_FROM_SET, False, self.wrench_in_loop, tick)
        self.pending = (rid, key, value, new, sp, self.request_id, tick + self.ack_within_ticks)

    def _send_request(self, sp: SPConfig, origin: int, quiet: bool, wrench_in_loop: bool, tick: int) -> None:
        """A new ``wm.sp_request`` from ``sp`` (``quiet``: with the filter's process noise at rest;
        ``wrench_in_loop``: with every wrist reading)."""
        self.request_id += 1
        sp_request_from_config(self.request.value, sp, self.rate_hz, self.request_id, origin, quiet, wrench_in_loop)
        self.request.publish(tick, Status.OK)
        self.quiet, self.wrench_in_loop = quiet, wrench_in_loop

    def _retune_set(self, rid: int, key: str, value: Any, new: dict[str, Any], sp: SPConfig, tick: int) -> None:
        """``nasrem set sp.retune.*``: its thresholds change at once; switching it on or off needs a
        restart (it changes the coordinator's lockstep inputs)."""
        retune = sp.retune
        if retune.enabled != (self.retune is not None):
            self.inbox.answer(rid, Status.ERROR, f"{key}: sp.retune.enabled is fixed for a run; restart it", tick)
            return
        if self.retune is not None:
            self.retune.configure(retune, self.rate_hz)
        self.inbox.document, self.sp = new, sp
        self.inbox.answer(rid, Status.OK, f"{key} = {value!r} applied by World Modeling at tick {tick}", tick)

    def _follow_feedback(self, tick: int) -> None:
        """TD's feedback (§2.1: a change of setting from TD's feedback on its results and its time
        constraints). With ``sp.retune``, the quieter filter while TD's plan is still and the arm at
        rest, the configured one once either moves (the Kalman filter only: ``none`` has no process
        noise). With a wrist rate divider, every wrist reading from the tick TD's law takes the wrench
        into its loop to the tick it lets it go, and every k-th one outside. Not while a set awaits SP's
        answer (one request in flight at a time)."""
        if self.pending is not None or not (self.retune is not None or self.follows_wrench):
            return
        self.feedback_setpoint.poll()
        if not self.feedback_setpoint.published:
            return
        quiet, in_loop = self.quiet, self.wrench_in_loop
        if self.follows_wrench:
            in_loop = bool(self.feedback_setpoint.value["wrench_in_loop"])
        if self.retune is not None and self.sp.filter.kind == "kalman":
            self.feedback_joints.poll()
            if self.feedback_joints.published:
                quiet = self.retune.update(tick, self.feedback_setpoint.value, self.feedback_joints.value)
        if quiet != self.quiet or in_loop != self.wrench_in_loop:
            self._send_request(self.sp, REQUEST_FROM_FEEDBACK, quiet, in_loop, tick)

    def cycle(self, tick: int, t_ns: int) -> None:
        self._serve_request(tick)
        self._follow_feedback(tick)
        if self.params.poll():
            self.algorithm = ALGORITHM_NAMES[int(self.params.value["algorithm"])]
            self.out.value["cz_kind"] = self.params.value["cz_kind"]
            self.cartesian_plan = int(self.params.value["space"]) != 0
        if self.obstacles.poll():
            self.n_obstacles = int(self.obstacles.value["count"])
        if self.operator.poll():  # §2.2: the operator passes C_o and Op_algorithm to World Modeling
            self.out.value["op_algorithm"] = self.operator.value["op_algorithm"]
            self.out.value["c_o_kind"] = self.operator.value["c_o_kind"]
        self._publish(tick)
