"""The Level-2 command interface (§2.2: in autonomous operation job assignment takes its commands from
Level 2's task decomposition): the one process through which clients command the servo level.

Each client writes its own slot ``l2.client<k>`` (claimed with a lock, :mod:`nasrem.interfaces.client_slots`) one
message at a time, and this process answers each on ``l2.reply<k>``:

- a motion (a joint goal with a duration or speed, a tool pose in a frame, a waypoint list) is checked
  (:mod:`nasrem.l2.validation`) from where the plan will be when it starts, and accepted into a
  queue (at most ``l2.queue_depth`` accepted and not done, at most ``l2.max_commands_per_s`` per
  client) or rejected with the reason; accepted ones go to the executor on
  ``l2.command`` one at a time (each once the executor has seen the one before), and the executor's
  ``td.progress`` turns into their statuses: ``active``, ``done``, ``aborted``;
- hold, resume and abort go to the executor the same way (an abort is answered once the arm stands);
- a set (``nasrem set``, a client's ``set``) is forwarded to ``cmd.request``, one at a time, each once
  the one before is answered, so two clients setting at once never share a record; its owner answers it;
- the command lease: one client commands at a time. A motion takes the lease when it is free; another
  client is ``rejected: busy (held by <name>)`` unless it takes the lease over explicitly. The lease
  is freed when its holder releases it or its process ends (its slot's lock goes with it).

A joint plan takes joint goals, waypoints and tool poses (solved into joint points); a Cartesian plan
takes tool poses (the straight line itself, :mod:`nasrem.td.pose_commands`) and, under hybrid_force,
force segments: approach, press, slide, release and retract from where the plan ends, with the run's
``td.force`` values and the segment's own (its safety limits stay the run's). A motion after a force
segment is checked once the segment is done (it ends where the surface is).

Commands are refused with the reason when the run does not take them: teleoperation (the operator
drives the set point), joint goals on a Cartesian plan, a force segment under another law, the
configured force task (``td.force.after_plan``), a force segment's latched safety event, a stopping run.
Every status is appended to ``hist.l2``; ``l2.state`` says who holds the lease.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from nasrem.config.nodes import L2NodeConfig
from nasrem.config.validation import validate_force_segment
from nasrem.errors import ConfigError
from nasrem.gds.status import Status
from nasrem.gds.views import LatestValue
from nasrem.interfaces.client_slots import SlotWatch
from nasrem.interfaces.records import MESSAGE_BYTES
from nasrem.interfaces.vocabulary import (
    FINAL_STATUSES,
    HELD_ABORTING,
    MAX_CLIENTS,
    NO_SLOT,
    OP_ALGORITHMS,
    PLAN_COMMANDS,
    POSE_FRAMES,
    REFUSED_NOT_HYBRID_FORCE,
    REFUSED_START_MOVED,
    CommandKind,
    CommandStatus,
    HoldReason,
)
from nasrem.l2.validation import Checked, CommandValidator, Rejected
from nasrem.requests import ack_record_for, send_request
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input

ACK_RECORDS = ("td.ack", "wm.ack", "op.ack", "l2.ack")
#: Commands a joint plan takes into its plan, and a Cartesian one.
JOINT_PLAN_COMMANDS = (CommandKind.MOVE_JOINTS, CommandKind.MOVE_POSE, CommandKind.WAYPOINTS)
CARTESIAN_PLAN_COMMANDS = (CommandKind.MOVE_POSE, CommandKind.FORCE)
REFUSALS = {
    REFUSED_START_MOVED: "the plan moved before it started (an abort)",
    REFUSED_NOT_HYBRID_FORCE: "the law is no longer hybrid_force (td.servo_algorithm was set): no force segment",
}
#: A forwarded set not answered by its owner in this long [s] no longer blocks the next one.
SET_ANSWER_TIMEOUT_S = 2.0


def _kind(v: np.ndarray) -> CommandKind:
    """A client message's kind (NONE for a number that is no CommandKind)."""
    k = int(v["kind"])
    return CommandKind(k) if k in CommandKind._value2member_map_ else CommandKind.NONE


def _text(b: Any) -> str:
    return bytes(b).decode("utf-8", "replace").rstrip("\0")


def _frame(v: np.ndarray) -> str:
    """A MOVE_POSE message's frame (``world`` when not given), or Rejected."""
    frame = _text(v["frame"]) or "world"
    if frame not in POSE_FRAMES:
        raise Rejected(f"frame {frame!r}: one of {', '.join(POSE_FRAMES)}")
    return frame


@dataclass
class _Command:
    command_id: int
    slot: int
    kind: CommandKind
    status: CommandStatus
    checked: Checked | None = None
    blend: bool = False  # the client asked to pass through its goal into the next motion
    blend_in: bool = False  # it may join the motion before without a stop (the join was checked)


class CommandInterfaceNode(Node):
    name = "l2"
    Config = L2NodeConfig

    @classmethod
    def declare(cls, config: L2NodeConfig) -> Ports:
        """Clients' slots and the executor's progress come from outside its cycle: all watched. In
        lockstep it keeps pace with the arm through the executor's command of the tick before (without
        an input it would run through all its ticks at once, before any client came), never holding
        the executor back (``holds_back=False``). In real time a client's write wakes it at once
        (``wake_on_any``), so a command waits for no grid point of the ``l2.rate_hz`` cycle."""
        return Ports(
            inputs=[Input("td.command", 1, holds_back=False)],
            watches=[
                *(f"l2.client{k}" for k in range(MAX_CLIENTS)),
                *ACK_RECORDS,
                "td.progress",
                "op.params",
            ],
            outputs=[
                "cmd.request",
                *(f"l2.reply{k}" for k in range(MAX_CLIENTS)),
                "l2.command",
                "l2.state",
                "hist.l2",
            ],
            wake_on_any=[f"l2.client{k}" for k in range(MAX_CLIENTS)],
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: L2NodeConfig = ctx.config
        self.ctx = ctx
        l2 = cfg.l2
        self.period_s = ctx.schedule.period_ns * 1e-9
        self.validator = CommandValidator(cfg.robot, l2, cfg.plant, np.array(cfg.start_q, dtype=float))
        self.queue_depth = l2.queue_depth
        self.min_gap_s = 1.0 / l2.max_commands_per_s
        self.lease_timeout_s = l2.lease_timeout_s
        self.joint_plan = not cfg.td.cartesian_plan
        self.law = cfg.td.servo_algorithm
        # hybrid_force's configured force task runs after the configured plan and owns it
        self.force_task = self.law == "hybrid_force" and cfg.td.force.after_plan
        self.force_values = dataclasses.asdict(cfg.td.force)  # a force segment's defaults
        self.seed_q = np.array(cfg.start_q, dtype=float)  # joints near the plan's end (an IK seed)
        self.clients = [ctx.reader(f"l2.client{k}") for k in range(MAX_CLIENTS)]
        self.client_values = [r.new_value() for r in self.clients]
        self.replies = [ctx.writer(f"l2.reply{k}") for k in range(MAX_CLIENTS)]
        self.answered = [int(self._reply_seq(k)) for k in range(MAX_CLIENTS)]
        self.last_message_s = [0.0] * MAX_CLIENTS
        self.last_motion_s = [0.0] * MAX_CLIENTS
        self.tokens = [float(self.queue_depth)] * MAX_CLIENTS
        self.command_out = ctx.writer("l2.command")
        self.state_out = ctx.writer("l2.state")
        self.events = ctx.ring_writer("hist.l2")
        self.event = self.events.new_sample()
        self.progress = LatestValue(ctx.reader("td.progress"))
        self.op_params = LatestValue(ctx.reader("op.params"))
        self.td_command = LatestValue(ctx.reader("td.command"))
        self.slots = SlotWatch(ctx.segment_path)
        self._acks = {name: LatestValue(ctx.reader(name)) for name in ACK_RECORDS}
        self._pending_set: tuple[int, str, int, float] | None = None  # (slot, ack record, request id, sent)
        self.commands: dict[int, _Command] = {}
        self.queue: list[_Command] = []
        self.last_motion: _Command | None = None  # the newest accepted motion (a next one may blend in)
        self.sent_id = 0  # the newest l2.command published
        self.last_id = 0
        self.lease_slot = NO_SLOT
        self.lease_name = ""
        self.lease_pid = 0
        self.abort_slot: tuple[int, int] | None = None  # (slot, seq) of an abort answered once done
        self.abort_id = 0
        self.tick = -1
        st = self.state_out.value
        st["lease_slot"] = NO_SLOT
        self._publish_state()

    def _reply_seq(self, k: int) -> int:
        return int(self.replies[k].value["seq"])

    # ---- the cycle ----------------------------------------------------------------------------------
    def cycle(self, tick: int, t_ns: int) -> None:
        self.tick = tick
        self.op_params.poll()
        self.td_command.poll()
        if self.progress.poll():
            self._follow_progress()
        self._check_slots()
        self._check_set_answer()
        for k in range(MAX_CLIENTS):
            self._serve(k)
        self._send_next()
        self._publish_state()

    def _why_not_motion(self, kind: CommandKind = CommandKind.NONE) -> str | None:
        """Why the run takes no command of ``kind`` now (None: it does; NONE: a hold, resume or abort)."""
        if not self.joint_plan and kind in (CommandKind.MOVE_JOINTS, CommandKind.WAYPOINTS):
            return (
                "the run's plan is Cartesian (td.trajectory.space: cartesian): it takes move_pose and force "
                "segments, not joint goals"
            )
        if kind == CommandKind.FORCE and (self.joint_plan or self.law != "hybrid_force"):
            return (
                "force segments run under td.servo_algorithm hybrid_force on a Cartesian plan "
                f"(this run: {self.law}, a {'joint' if self.joint_plan else 'Cartesian'} plan)"
            )
        if self.force_task:
            return "the force task owns the plan (td.servo_algorithm: hybrid_force, td.force.after_plan: true)"
        if self.progress.published and bool(self.progress.value["latched"]):
            p = self.progress.value
            reason = HoldReason(int(p["failed_reason"])).name.lower()
            return f"force segment {int(p['failed_id'])} ended on {reason}: the arm holds for good (stop the run)"
        if self.op_params.published and int(self.op_params.value["op_algorithm"]) == OP_ALGORITHMS["teleoperation"]:
            return "teleoperation: the operator drives the set point (operator.algorithm)"
        if self.td_command.published and int(self.td_command.value["hold_reason"]) == HoldReason.STOPPED:
            return "the run is stopping"
        if not self.progress.published:
            return "the executor has not started"
        return None

    # ---- clients --------------------------------------------------------------------------------------
    def _check_slots(self) -> None:
        """A lease whose holder's process ended (its slot's lock is gone) is freed."""
        if self.lease_slot == NO_SLOT:
            return
        gone = not self.slots.held(self.lease_slot)
        silent = (
            self.lease_timeout_s > 0 and time.monotonic() - self.last_message_s[self.lease_slot] > self.lease_timeout_s
        )
        if gone or silent:
            why = "its process ended" if gone else f"silent for {self.lease_timeout_s:g} s"
            self._log(
                0, self.lease_slot, CommandKind.RELEASE, CommandStatus.OK, f"lease of {self.lease_name} freed: {why}"
            )
            self.lease_slot, self.lease_name, self.lease_pid = NO_SLOT, "", 0

    def _serve(self, k: int) -> None:
        reader = self.clients[k]
        if not reader.seq():
            return
        v = self.client_values[k]
        meta = reader.read(v)
        if not meta.consistent or int(v["seq"]) <= self.answered[k]:
            return
        kind = _kind(v)
        now = time.monotonic()
        if kind in PLAN_COMMANDS and not self._within_rate(k, now):
            rate = f"{1 / self.min_gap_s:g}"
            self._reply(k, v, 0, CommandStatus.REJECTED, f"too fast: at most {rate} commands per second")
            return
        if kind == CommandKind.SET and self._pending_set is not None:
            return  # the set before is not answered yet: this one waits (the client waits for its reply)
        if kind == CommandKind.ABORT and self.abort_slot is not None:
            return
        self.last_message_s[k] = now
        name = _text(v["name"]) or f"pid {int(v['pid'])}"
        if kind == CommandKind.LEASE:
            self._lease(k, v, name)
            return
        if kind == CommandKind.RELEASE:
            if self.lease_slot == k:
                self.lease_slot, self.lease_name, self.lease_pid = NO_SLOT, "", 0
            self._reply(k, v, 0, CommandStatus.OK, "lease released")
            return
        if kind == CommandKind.NONE:
            self._reply(k, v, 0, CommandStatus.REJECTED, f"unknown command kind {int(v['kind'])}")
            return
        if self.lease_slot not in (NO_SLOT, k):
            self._reply(k, v, 0, CommandStatus.REJECTED, f"busy (held by {self.lease_name})")
            return
        if kind == CommandKind.SET:
            self._forward_set(k, v)
            return
        why = self._why_not_motion(kind if kind in PLAN_COMMANDS else CommandKind.NONE)
        if why is not None:
            self._reply(k, v, 0, CommandStatus.REJECTED, why)
            return
        if self.lease_slot == NO_SLOT:
            self._take_lease(k, name, int(v["pid"]))
        if kind in PLAN_COMMANDS:
            self._motion(k, v, kind)
        else:
            self._hold_resume_abort(k, v, kind)

    def _within_rate(self, k: int, now: float) -> bool:
        """A token bucket per client: bursts up to the queue's depth, ``l2.max_commands_per_s`` sustained."""
        rate = 1.0 / self.min_gap_s
        elapsed = now - self.last_motion_s[k] if self.last_motion_s[k] else float("inf")
        self.tokens[k] = min(float(self.queue_depth), self.tokens[k] + elapsed * rate)
        self.last_motion_s[k] = now
        if self.tokens[k] < 1.0:
            return False
        self.tokens[k] -= 1.0
        return True

    def _lease(self, k: int, v: np.ndarray, name: str) -> None:
        if self.lease_slot not in (NO_SLOT, k) and not bool(v["take_over"]):
            self._reply(k, v, 0, CommandStatus.REJECTED, f"busy (held by {self.lease_name})")
            return
        before = self.lease_name if self.lease_slot not in (NO_SLOT, k) else None
        self._take_lease(k, name, int(v["pid"]))
        self._reply(k, v, 0, CommandStatus.OK, f"lease taken over from {before}" if before else "lease held")

    def _take_lease(self, k: int, name: str, pid: int) -> None:
        self.lease_slot, self.lease_name, self.lease_pid = k, name, pid
        self._log(0, k, CommandKind.LEASE, CommandStatus.OK, f"lease held by {name}")

    def _last_untaken(self) -> Checked | None:
        """The newest accepted command the executor has not taken into its plan yet (queued, or sent and
        not seen): the plan ends at its end once it is taken. None: the plan's end is td.progress's."""
        for queued in reversed(self.queue):
            if queued.checked is not None:
                return queued.checked
        if self.sent_id > int(self.progress.value["seen_id"]) and self.sent_id in self.commands:
            return self.commands[self.sent_id].checked
        return None

    def _plan_end(self) -> np.ndarray:
        """A joint plan: where it will be when the next accepted command starts."""
        c = self._last_untaken()
        return c.points[-1] if c is not None else np.array(self.progress.value["plan_end_q"], dtype=float)

    def _plan_end_pose(self) -> np.ndarray:
        """A Cartesian plan: the tool pose where it will be when the next accepted command starts.
        Rejected while a force segment is not done: it ends where the surface is."""
        for cmd in self.commands.values():
            if cmd.kind == CommandKind.FORCE and cmd.status not in FINAL_STATUSES:
                raise Rejected(
                    f"force segment {cmd.command_id} ends where the surface is: send the next motion once it is done"
                )
        c = self._last_untaken()
        if c is None:
            return np.array(self.progress.value["plan_end_T"], dtype=float)
        assert c.T_goal is not None  # (a pose line: a force segment not yet done was refused above)
        return c.T_goal

    def _motion(self, k: int, v: np.ndarray, kind: CommandKind) -> None:
        if self.abort_slot is not None:
            self._reply(k, v, 0, CommandStatus.REJECTED, "an abort is under way")
            return
        waiting = sum(
            c.kind in PLAN_COMMANDS and c.status in (CommandStatus.ACCEPTED, CommandStatus.ACTIVE)
            for c in self.commands.values()
        )
        if waiting >= self.queue_depth:
            self._reply(k, v, 0, CommandStatus.REJECTED, f"queue full ({waiting} commands accepted and not done)")
            return
        n = int(v["n_points"])
        try:
            if not self.joint_plan:
                checked = self._cartesian(v, kind)
            else:
                start = self._plan_end()
                if kind == CommandKind.MOVE_JOINTS:
                    goal = v["points"][0]
                    checked = self.validator.move_joints(start, goal, float(v["duration_s"]), float(v["speed"]))
                elif kind == CommandKind.WAYPOINTS:
                    checked = self.validator.waypoints(start, v["points"][:n], v["durations"][:n])
                else:
                    frame, dur, speed = _frame(v), float(v["duration_s"]), float(v["speed"])
                    checked = self.validator.move_pose(start, v["T"], frame, dur, speed)
        except Rejected as exc:
            self._reply(k, v, 0, CommandStatus.REJECTED, str(exc))
            return
        cid = self._new_id()
        cmd = _Command(cid, k, kind, CommandStatus.ACCEPTED, checked, bool(v["blend"]) and self.joint_plan)
        blended = self._blend(cmd)
        self.commands[cid] = cmd
        self.queue.append(cmd)
        T = float(checked.durations.sum())
        if kind == CommandKind.FORCE:
            said = "accepted: a force segment from the plan's end"
        elif not self.joint_plan:
            said = f"accepted: {checked.duration_s:.3g} s along the line"
        else:
            said = f"accepted: {T:.3g} s, {len(checked.points) - 1} segments{blended}"
        self._reply(k, v, cid, CommandStatus.ACCEPTED, said)
        self._log(cid, k, kind, CommandStatus.ACCEPTED, said.removeprefix("accepted: "))

    def _cartesian(self, v: np.ndarray, kind: CommandKind) -> Checked:
        """A Cartesian plan's command checked from the plan's end pose: a pose line or a force segment."""
        T_end = self._plan_end_pose()
        if kind == CommandKind.FORCE:
            text = _text(v["value"]) or "{}"
            try:
                values = validate_force_segment(self.force_values, yaml.safe_load(text))
            except yaml.YAMLError as exc:
                raise Rejected(f"the force segment's values are no YAML mapping ({exc})") from None
            except ConfigError as exc:
                raise Rejected(str(exc)) from None
            checked = self.validator.force_segment(self.seed_q, T_end, values)
        else:
            frame, dur, speed = _frame(v), float(v["duration_s"]), float(v["speed"])
            checked = self.validator.move_pose(self.seed_q, v["T"], frame, dur, speed, T_start=T_end)
        self.seed_q = checked.points[-1]
        return checked

    def _blend(self, cmd: _Command) -> str:
        """Whether ``cmd`` may join the motion before it without a stop: that one asked to pass through
        its goal (``blend``), has not finished, ends where ``cmd`` starts, and the joined path passes
        every check (else ``cmd`` runs from rest, as checked). Returns what the reply adds."""
        before = self.last_motion
        self.last_motion = cmd
        if before is None or not before.blend or before.checked is None or cmd.checked is None:
            return ""
        if before.status not in (CommandStatus.ACCEPTED, CommandStatus.ACTIVE):
            return ""
        if np.abs(before.checked.points[-1] - cmd.checked.points[0]).max() > 1e-12:
            return ""
        try:
            self.validator.check_blend(before.checked, cmd.checked)
        except Rejected as exc:
            return f"; from rest after command {before.command_id}, not blended ({exc})"
        cmd.blend_in = True
        return f"; joins command {before.command_id} without a stop (if the plan has not reached the blend yet)"

    def _hold_resume_abort(self, k: int, v: np.ndarray, kind: CommandKind) -> None:
        cid = self._new_id()
        self.commands[cid] = _Command(cid, k, kind, CommandStatus.ACCEPTED)
        if kind == CommandKind.ABORT:
            for c in self.queue:  # never sent: aborted here
                self._set_status(c, CommandStatus.ABORTED, "aborted before it started")
            self.queue.clear()
            self.abort_slot = (k, int(v["seq"]))
            self.abort_id = cid
            self.answered[k] = int(v["seq"])  # answered when the arm stands (_follow_progress)
        else:
            self._reply(
                k, v, cid, CommandStatus.OK, "hold: decelerating to rest" if kind == CommandKind.HOLD else "resumed"
            )
        self.queue.insert(0, self.commands[cid])  # before any queued motion

    def _forward_set(self, k: int, v: np.ndarray) -> None:
        key, value = _text(v["key"]), _text(v["value"])
        try:
            ack = ack_record_for(key)
        except ConfigError as exc:
            self._reply(k, v, 0, CommandStatus.REJECTED, str(exc))
            return
        # cmd.request's writer is opened here, at the first set: a single-process test or a replay that
        # writes it itself (as process l2) has no client, so this process never takes it from them.
        rid = send_request(self.ctx, key, value, pid=int(v["pid"]))
        self._pending_set = (k, ack, rid, time.monotonic())
        r = self.replies[k].value
        r["request_id"] = rid
        r["ack_record"] = ack.encode()
        self._reply(k, v, 0, CommandStatus.OK, f"forwarded as request {rid}; {ack} answers it")

    def _check_set_answer(self) -> None:
        if self._pending_set is None:
            return
        _, ack, rid, sent = self._pending_set
        reader = self._acks[ack]
        reader.poll()
        answered = reader.published and int(reader.value["request_id"]) >= rid
        if answered or time.monotonic() - sent > SET_ANSWER_TIMEOUT_S:
            self._pending_set = None

    # ---- the executor ---------------------------------------------------------------------------------
    def _send_next(self) -> None:
        """The next queued command to the executor, once it has seen the one before."""
        if not self.queue or not self.progress.published:
            return
        if self.sent_id and int(self.progress.value["seen_id"]) < self.sent_id:
            return
        cmd = self.queue.pop(0)
        out = self.command_out.value
        out["command_id"] = cmd.command_id
        out["kind"] = int(cmd.kind)
        out["blend_in"] = cmd.blend_in
        c = cmd.checked
        if c is not None:
            pts, durs = c.points, c.durations
            out["n_points"] = len(pts)
            out["points"][: len(pts)] = pts
            out["durations"][: len(durs)] = durs
            if c.T_start is not None:  # a Cartesian plan's: the line or the force segment
                out["T_start"] = c.T_start
                out["T_goal"] = c.T_goal if c.T_goal is not None else c.T_start
                out["duration_s"] = c.duration_s
                out["force"] = c.force if c.force is not None else 0.0
        else:
            out["n_points"] = 0
        self.sent_id = cmd.command_id
        self.command_out.publish(self.tick, Status.OK)

    def _follow_progress(self) -> None:
        p = self.progress.value
        active, done, aborted_to, rejected = (int(p[f]) for f in ("active_id", "done_id", "aborted_to", "rejected_id"))
        for cid, c in list(self.commands.items()):
            if c.status in (CommandStatus.DONE, CommandStatus.ABORTED, CommandStatus.REJECTED, CommandStatus.OK):
                continue
            if c.kind not in PLAN_COMMANDS:
                if cid <= int(p["seen_id"]) and c.kind != CommandKind.ABORT:
                    self._set_status(c, CommandStatus.OK, c.kind.name.lower())
                continue
            if cid == rejected:
                why = REFUSALS.get(int(p["rejected_reason"]), "refused by the executor")
                self._set_status(c, CommandStatus.REJECTED, why)
            elif cid == int(p["failed_id"]):
                reason = HoldReason(int(p["failed_reason"])).name.lower()
                then = "the arm holds for good" if bool(p["latched"]) else "the arm holds where it happened"
                self._set_status(c, CommandStatus.ABORTED, f"{reason}: {then}")
            elif cid <= done:
                err = float(p["done_error"]) if cid == done else float("nan")
                what = "largest joint error" if self.joint_plan else "tool position error [m]"
                self._set_status(c, CommandStatus.DONE, f"at the goal ({what} {err:.2g})")
            elif cid <= aborted_to and cid <= int(p["taken_id"]):
                self._set_status(c, CommandStatus.ABORTED, "aborted")
            elif cid == active and c.status == CommandStatus.ACCEPTED:
                self._set_status(c, CommandStatus.ACTIVE, "")
        if self.abort_slot is not None and int(p["seen_id"]) >= self.abort_id and int(p["held"]) != HELD_ABORTING:
            k, seq = self.abort_slot
            self.abort_slot = None
            self._set_status(self.commands[self.abort_id], CommandStatus.OK, "aborted: the arm stands")
            self._write_reply(k, seq, self.abort_id, CommandStatus.OK, "aborted: the arm stands")

    def _set_status(self, c: _Command, status: CommandStatus, message: str) -> None:
        c.status = status
        self._log(c.command_id, c.slot, c.kind, status, message)

    # ---- records --------------------------------------------------------------------------------------
    def _new_id(self) -> int:
        self.last_id += 1
        return self.last_id

    def _reply(self, k: int, v: np.ndarray, cid: int, status: CommandStatus, message: str) -> None:
        self.answered[k] = int(v["seq"])
        self._write_reply(k, int(v["seq"]), cid, status, message)
        if status == CommandStatus.REJECTED:
            self._log(
                cid,
                k,
                _kind(v),
                status,
                message,
            )

    def _write_reply(self, k: int, seq: int, cid: int, status: CommandStatus, message: str) -> None:
        r = self.replies[k].value
        r["seq"] = seq
        r["command_id"] = cid
        r["status"] = int(status)
        r["message"] = message.encode("utf-8", "replace")[: MESSAGE_BYTES - 1]
        self.replies[k].publish(self.tick, Status.OK if status != CommandStatus.REJECTED else Status.ERROR)

    def _log(self, cid: int, slot: int, kind: CommandKind, status: CommandStatus, message: str) -> None:
        e = self.event
        e["tick"] = self.tick
        e["command_id"] = cid
        e["slot"] = slot
        e["kind"] = int(kind)
        e["status"] = int(status)
        e["message"] = message.encode("utf-8", "replace")[: MESSAGE_BYTES - 1]
        self.events.append(e)

    def _publish_state(self) -> None:
        st = self.state_out.value
        st["lease_slot"] = self.lease_slot
        st["lease_name"] = self.lease_name.encode()[:31]
        st["lease_pid"] = self.lease_pid
        st["last_id"] = self.last_id
        st["queued"] = len(self.queue)
        why = self._why_not_motion()
        st["accepting"] = why is None
        st["why_not"] = (why or "").encode()[: MESSAGE_BYTES - 1]
        self.state_out.publish(self.tick, Status.OK)

    def shutdown(self) -> None:
        self.slots.close()
