"""A Python program's handle on a live run on this machine: its state, its records, and commands through
the Level-2 command interface (:mod:`nasrem.l2`).

The client attaches to the run's segment, claims a client slot (:mod:`nasrem.interfaces.client_slots`) and writes its
messages there, one at a time, each answered by the interface. It never writes a record another
process writes, so any number of clients (up to the slots) run at once; one of them holds the command
lease. Units: joint positions [rad | m], poses 4x4 in the world frame [m], durations [s].
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from nasrem.errors import NasremError
from nasrem.gds.cleanup import list_segments
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.interfaces.client_slots import ClientSlot, SlotsFull
from nasrem.interfaces.records import KEY_BYTES, VALUE_BYTES
from nasrem.interfaces.vocabulary import (
    MAX_COMMAND_POINTS,
    NO_SLOT,
    STATUS_NAMES,
    CommandKind,
    CommandStatus,
    HoldReason,
    Mode,
)
from nasrem.requests import ANSWERED_BY, wait_for_answer

#: How long [s] to wait for the interface to answer a message (a pose goal's checks take the longest).
ANSWER_TIMEOUT_S = 30.0
PREFIX = "nasrem_"


class ClientError(NasremError):
    """The run cannot be reached or did not answer."""


def find_segment(target: str | None) -> str:
    """The segment of run ``target`` (a run id or a segment name), or of the only live run."""
    live = [s for s in list_segments() if s.alive]
    if target:
        name = target if target.startswith(PREFIX) else PREFIX + target
        if not any(s.name == name for s in live):
            raise ClientError(f"no live run {target!r} (live: {', '.join(s.name for s in live) or 'none'})")
        return name
    if not live:
        raise ClientError("no running nasrem system found (start one with 'nasrem run CONFIG')")
    if len(live) > 1:
        raise ClientError(f"several runs are live ({', '.join(s.name for s in live)}); connect(run_id) picks one")
    return live[0].name


@dataclass(frozen=True)
class ArmState:
    """The newest records, typed: SP's filtered state, the executor's set point, command and mode."""

    tick: int  # the sensor sample of q, qd
    q: np.ndarray  # [rad | m]
    qd: np.ndarray  # [rad/s | m/s]
    q_d: np.ndarray  # the plan's set point
    tau: np.ndarray  # the executor's τ_act [N m]
    mode: str  # starting, running, hold
    hold_reason: str  # none, stale_state, ..., stopped
    plan_time_s: float
    active_command: int  # the Level-2 command the plan is in (0: none)
    lease_holder: str  # the client holding the command lease ("": none)


def _status_text(status: int, message: str) -> str:
    name = STATUS_NAMES.get(CommandStatus(status), str(status)) if status in CommandStatus._value2member_map_ else "?"
    return f"{name}: {message}" if status == CommandStatus.REJECTED else name


class Command:
    """An accepted (or rejected) command: its id and its status as the run reports it."""

    def __init__(self, arm: Arm, command_id: int, status: int, message: str) -> None:
        self.arm = arm
        self.id = command_id
        self._status = status
        self.message = message

    @property
    def status(self) -> str:
        """``accepted``, ``active``, ``done``, ``aborted`` or ``rejected: <why>`` (now)."""
        if self.id:
            self.arm._drain_events()
            got = self.arm._events.get(self.id)
            if got is not None:
                self._status, self.message = got
        return _status_text(self._status, self.message)

    @property
    def final(self) -> bool:
        self.status  # noqa: B018 (refreshes)
        return self._status in (CommandStatus.DONE, CommandStatus.ABORTED, CommandStatus.REJECTED, CommandStatus.OK)

    def wait(self, timeout: float | None = None) -> str:
        """Wait until the command is done, aborted or rejected (or ``timeout`` [s] passed); its status."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.final:
            if deadline is not None and time.monotonic() >= deadline:
                break
            self.arm._events_reader.wait_new(0.05)
        return self.status

    def __repr__(self) -> str:
        return f"Command({self.id}, {self.status!r})"


class Arm:
    """A connection to a live run (see the module docstring); use :func:`nasrem.connect`."""

    def __init__(self, target: str | None = None, name: str | None = None) -> None:
        self.segment = find_segment(target)
        probe = GlobalDataSystem.attach_any(self.segment, process="client")
        layout = probe.layout
        probe.close()
        self.gds = GlobalDataSystem.attach(self.segment, layout, process="client")
        try:
            self.slot = ClientSlot.claim(self.gds.path)
        except SlotsFull as exc:
            self.gds.close()
            raise ClientError(str(exc)) from None
        k = self.slot.index
        self.name = (name or f"{os.path.basename(sys.argv[0]) or 'python'}[{os.getpid()}]")[:31]
        self._out = self.gds.writer(f"l2.client{k}")
        self._reply = self.gds.reader(f"l2.reply{k}")
        self._reply_value = self._reply.new_value()
        self._reply.read(self._reply_value)
        self._seq = max(int(self._out.value["seq"]), int(self._reply_value["seq"]))
        self.dof = self._out.value["points"].shape[1]
        self._events_reader = self.gds.ring_reader("hist.l2", start="now")
        self._events_buf = self._events_reader.new_buffer(256)
        self._events: dict[int, tuple[int, str]] = {}
        self._readers: dict[str, Any] = {}

    # ---- state and records ------------------------------------------------------------------------
    def read(self, record: str) -> np.ndarray:
        """A copy of record ``record``'s newest value (any record of the run, by name)."""
        r = self._readers.get(record)
        if r is None:
            r = self._readers[record] = (self.gds.reader(record), None)
        reader, _ = r
        value = reader.new_value()
        reader.read(value)
        return value

    def state(self) -> ArmState:
        js, cmd, sp, pr, st = (
            self.read(r) for r in ("sp.joint_state", "td.command", "td.setpoint", "td.progress", "l2.state")
        )
        return ArmState(
            tick=int(js["src_tick"]),
            q=js["q"].copy(),
            qd=js["qd"].copy(),
            q_d=sp["q_d"].copy(),
            tau=cmd["tau"].copy(),
            mode=Mode(int(cmd["mode"])).name.lower(),
            hold_reason=HoldReason(int(cmd["hold_reason"])).name.lower(),
            plan_time_s=float(sp["plan_time_s"]),
            active_command=int(pr["active_id"]),
            lease_holder=st["lease_name"].item().decode() if int(st["lease_slot"]) != NO_SLOT else "",
        )

    def subscribe(self, record: str, rate_hz: float = 100.0) -> Iterator[np.ndarray]:
        """Copies of ``record``'s newest value, each a new publication, at most ``rate_hz`` a second."""
        reader = self.gds.reader(record)
        value = reader.new_value()
        period = 1.0 / rate_hz
        seq = 0
        next_t = time.monotonic()
        while True:
            now = time.monotonic()
            if now < next_t:
                time.sleep(next_t - now)
            next_t += period
            seq = reader.wait_newer(seq, 1.0)
            if not seq:
                continue
            reader.read(value)
            yield value.copy()

    # ---- commands -------------------------------------------------------------------------------------
    def _send(self, kind: CommandKind, timeout_s: float = ANSWER_TIMEOUT_S, **fields: Any) -> np.ndarray:
        v = self._out.value
        self._seq += 1
        v["seq"] = self._seq
        v["kind"] = int(kind)
        v["pid"] = os.getpid()
        v["name"] = self.name.encode()
        v["take_over"] = bool(fields.pop("take_over", False))
        for key, value in fields.items():
            v[key] = value
        self._out.publish(self._seq, Status.OK)
        deadline = time.monotonic() + timeout_s
        seq = self._reply.seq()
        while time.monotonic() < deadline:
            meta = self._reply.read(self._reply_value)
            if meta.consistent and int(self._reply_value["seq"]) == self._seq:
                return self._reply_value.copy()
            seq = self._reply.wait_newer(meta.seq or seq, 0.05)
        raise ClientError(f"no answer from the run's command interface within {timeout_s:g} s")

    def _command(self, kind: CommandKind, **fields: Any) -> Command:
        r = self._send(kind, **fields)
        cmd = Command(self, int(r["command_id"]), int(r["status"]), r["message"].item().decode("utf-8", "replace"))
        return cmd

    def _points(self, points: Any) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.ndim == 1:
            p = p[None, :]
        if p.shape[1] != self.dof or len(p) > MAX_COMMAND_POINTS - 1:
            raise ValueError(
                f"expected up to {MAX_COMMAND_POINTS - 1} points of {self.dof} joint values, got {p.shape}"
            )
        out = np.zeros((MAX_COMMAND_POINTS, self.dof))
        out[: len(p)] = p
        return out

    def move_joints(
        self, q: Any, duration: float | None = None, speed: float | None = None, blend: bool = False
    ) -> Command:
        """To joint positions ``q`` in ``duration`` [s], or at ``speed`` (a share of the joints' velocity
        and acceleration limits; default 0.5), at rest at both ends; with ``blend``, through ``q``
        without stopping if the next motion is sent before this one's last segment starts (the joined
        path is checked like any; if it fails, or comes late, the next starts from rest)."""
        return self._command(
            CommandKind.MOVE_JOINTS,
            n_points=1,
            points=self._points(q),
            duration_s=duration or 0.0,
            speed=speed or 0.0,
            blend=blend,
        )

    def move_pose(
        self,
        T: Any,
        duration: float | None = None,
        frame: str = "world",
        speed: float | None = None,
        blend: bool = False,
    ) -> Command:
        """The tool along the straight line to pose ``T`` (4x4) in ``frame``: ``world``, or ``tool``
        (relative to the tool's pose when the move starts: ``T`` with a z offset moves along the tool's z).
        ``blend``: as for :meth:`move_joints` (the corner is rounded in joint space)."""
        return self._command(
            CommandKind.MOVE_POSE,
            T=np.asarray(T, dtype=float),
            frame=frame.encode(),
            duration_s=duration or 0.0,
            speed=speed or 0.0,
            blend=blend,
        )

    def force_segment(self, **values: Any) -> Command:
        """A force segment from where the plan ends (a hybrid_force run on a Cartesian plan): approach
        along ``direction`` until contact, press at ``set_point_n``, slide by ``slide_m``, release,
        retract by ``retract_m``. ``values`` are ``td.force`` keys (``direction``, ``set_point_n``,
        ``approach_speed_m_s``, ``approach_max_travel_m``, ``contact_n``, ``ramp_s``, ``press_s``,
        ``slide_m``, ``slide_s``, ``release_s``, ``retract_m``, ``retract_s``; units as in the config);
        the others are the run's. ``done`` once retracted; ``aborted: <safety event>: ...`` (no contact
        within the travel, contact lost, the force limit, a wrist fault)."""
        text = json.dumps({k: (np.asarray(v, dtype=float).tolist()) for k, v in values.items()})
        if len(text.encode()) >= VALUE_BYTES:
            raise ValueError(f"the force segment's values take {len(text)} bytes, at most {VALUE_BYTES - 1}")
        return self._command(CommandKind.FORCE, value=text.encode())

    def move_waypoints(self, points: Any, durations: Any, blend: bool = False) -> Command:
        """Through joint waypoints, ``durations[i]`` [s] the segment to waypoint i (``blend``: as for
        :meth:`move_joints`, at the last waypoint)."""
        p = self._points(points)
        d = np.zeros(MAX_COMMAND_POINTS)
        dur = np.atleast_1d(np.asarray(durations, dtype=float))
        d[: len(dur)] = dur
        n = len(np.atleast_2d(points))
        return self._command(CommandKind.WAYPOINTS, n_points=n, points=p, durations=d, blend=blend)

    def hold(self) -> str:
        """Decelerate along the path and stand (the active command stays active until resume)."""
        return self._command(CommandKind.HOLD).wait(ANSWER_TIMEOUT_S)

    def resume(self) -> str:
        return self._command(CommandKind.RESUME).wait(ANSWER_TIMEOUT_S)

    def abort(self) -> str:
        """Decelerate, then drop the active and every queued command; returns once the arm stands."""
        return self._command(CommandKind.ABORT).status

    def take_lease(self, take_over: bool = False) -> str:
        """Hold the command lease (``take_over``: from another client); ``ok`` or ``rejected: busy ...``."""
        return self._command(CommandKind.LEASE, take_over=take_over).status

    def release(self) -> str:
        return self._command(CommandKind.RELEASE).status

    def set(self, key: str, value: Any, timeout: float = 5.0) -> str:
        """``nasrem set KEY=VALUE`` from a program: the same validation and answer. Returns ``ok: <message>``,
        ``error: <why>`` (refused by the key's owner), ``rejected: <why>`` (no owner, or another client
        holds the lease) or ``no answer: ...``."""
        text = value if isinstance(value, str) else json.dumps(value)
        status, message = self.set_request(key, text, timeout)
        if status == Status.NO_DATA:
            return f"no answer: {message}"
        return f"{Status.name_of(status).lower()}: {message}"

    def set_request(self, key: str, value_text: str, timeout: float = 5.0) -> tuple[int, str]:
        """Send a set (YAML ``value_text``) and wait for its owner's answer: (Status code, message);
        Status.NO_DATA when no answer came within ``timeout`` [s] (the owner may still apply it)."""
        t0 = time.monotonic()
        try:
            r = self._send(
                CommandKind.SET,
                timeout_s=timeout,
                key=key.encode()[: KEY_BYTES - 1],
                value=value_text.encode()[: VALUE_BYTES - 1],
            )
        except ClientError:
            return Status.NO_DATA, (
                f"no answer from the command interface (l2) within {timeout:g} s; the request may still be "
                "applied: check l2.state with nasrem inspect"
            )
        timeout = max(timeout - (time.monotonic() - t0), 0.0)
        message = r["message"].item().decode("utf-8", "replace")
        if int(r["status"]) != CommandStatus.OK:
            return Status.ERROR, message
        ack, rid = r["ack_record"].item().decode(), int(r["request_id"])
        answer = wait_for_answer(self.gds, ack, rid, timeout)
        if answer is None:
            owner = ANSWERED_BY.get(ack, f"the writer of {ack}")
            return Status.NO_DATA, (
                f"no answer from the {owner} within {timeout:g} s; the request may still be applied: "
                f"check {ack} with nasrem inspect"
            )
        return int(answer["status"]), answer["message"].item().decode("utf-8", "replace")

    def _drain_events(self) -> None:
        while True:
            n, _ = self._events_reader.read_new(self._events_buf)
            for e in self._events_buf[:n]:
                self._events[int(e["command_id"])] = (int(e["status"]), e["message"].item().decode("utf-8", "replace"))
            if n < len(self._events_buf):
                return

    # ---- teardown -------------------------------------------------------------------------------------
    def close(self) -> None:
        """Release the slot (and with it the lease) and detach."""
        self.slot.release()
        self.gds.close()

    def __enter__(self) -> Arm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
