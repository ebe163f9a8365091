"""The client over the network: ``nasrem.connect("zenoh:tcp/HOST:7447")`` gives the same API as a local
:class:`nasrem.client.local.Arm`, through a run's Zenoh bridge (:mod:`nasrem.bridge.server`).

The client is a Zenoh peer that connects to the bridge's endpoint only; it declares a liveliness token
(``nasrem/<run>/client/<name>``) for as long as it lives, so the bridge gives its slot and lease back
when it ends or its session is lost. Records come as ``nasrem.record/1`` JSON documents; a value is
returned as a numpy structured array of the record's fields, as the local client returns it.
"""

from __future__ import annotations

import atexit
import os
import queue
import sys
import threading
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from nasrem.bridge.payload import (
    COMMAND_SCHEMA,
    INFO_SCHEMA,
    RECORD_SCHEMA,
    SchemaMismatch,
    command_request,
    dumps,
    loads,
)
from nasrem.bridge.settings import client_config
from nasrem.client.local import ANSWER_TIMEOUT_S, ArmState, ClientError
from nasrem.interfaces.vocabulary import STATUS_NAMES, CommandStatus

if TYPE_CHECKING:
    from nasrem.bridge.remote_device import RemoteInputDevice

#: How long [s] a query waits for the bridge (a command's answer waits for the run's checks).
QUERY_TIMEOUT_S = 5.0
POLL_S = 0.02


def _as_array(fields: dict[str, Any]) -> np.ndarray:
    """A record document's fields as a one-element structured array (NaN for JSON null)."""
    dtype: list[Any] = []
    values: list[Any] = []
    for name, v in fields.items():
        if isinstance(v, str):
            dtype.append((name, f"S{max(1, len(v.encode()))}"))
            values.append(v.encode())
            continue
        a = np.array([np.nan if x is None else x for x in np.ravel(np.array(v, dtype=object))], dtype=float)
        shape = np.shape(v)
        if all(isinstance(x, int) and not isinstance(x, bool) for x in np.ravel(np.array(v, dtype=object))):
            a = a.astype(np.int64)
        dtype.append((name, a.dtype, shape) if shape else (name, a.dtype))
        values.append(a.reshape(shape) if shape else a[0])
    out = np.zeros((), dtype=dtype)
    for (name, *_), v in zip(dtype, values, strict=True):
        out[name] = v
    return out


def _error_text(reply: zenoh.Reply) -> str:
    err = reply.err
    return str(err.payload.to_string()) if err is not None else "no reply"


class RemoteCommand:
    """A command sent over the bridge: its id and status, as :class:`nasrem.client.local.Command`."""

    def __init__(self, arm: RemoteArm, answer: dict[str, Any]) -> None:
        self.arm = arm
        self.id = int(answer.get("id", 0))
        self._name = str(answer["status"])
        self.message = str(answer.get("message", ""))

    def _refresh(self, query: bool = False) -> None:
        """The newest status: from the bridge's events, or (``query``) by asking it."""
        if self._name in _FINAL or not self.id:
            return
        got = self.arm._statuses.get(self.id)
        if got is not None:
            self._name, self.message = got
        elif query:
            a = self.arm._command("status", id=self.id)
            self._name, self.message = str(a["status"]), str(a.get("message", ""))

    @property
    def status(self) -> str:
        self._refresh(query=True)
        return f"{self._name}: {self.message}" if self._name in ("rejected", "error") else self._name

    @property
    def final(self) -> bool:
        self._refresh()
        return self._name in _FINAL

    def wait(self, timeout: float | None = None) -> str:
        """Wait on the bridge's status events until the command is done, aborted or rejected (or
        ``timeout`` [s] passed; asks the bridge once a second in case an event was lost)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        next_query = time.monotonic() + 1.0
        with self.arm._changed:
            while not self.final:
                now = time.monotonic()
                if deadline is not None and now >= deadline:
                    break
                if now >= next_query:
                    self.arm._changed.release()
                    try:
                        self._refresh(query=True)
                    finally:
                        self.arm._changed.acquire()
                    next_query = now + 1.0
                    continue
                self.arm._changed.wait(min(next_query, deadline or next_query) - now)
        return self.status

    def __repr__(self) -> str:
        return f"RemoteCommand({self.id}, {self.status!r})"


_FINAL = ("rejected", "done", "aborted", "ok", "error")


class RemoteArm:
    """A run reached over Zenoh at ``endpoint`` (e.g. ``tcp/127.0.0.1:7447``); see the module docstring.

    ``run``: which run when the bridge's peer serves several (default: the only one that answers);
    ``user``/``password``: Zenoh's user-password authentication, when the bridge asks for it.
    """

    def __init__(
        self,
        endpoint: str,
        name: str | None = None,
        run: str | None = None,
        user: str | None = None,
        password: str | None = None,
    ) -> None:
        self.endpoint = endpoint
        try:
            self.session = zenoh.open(client_config(endpoint, user, password))
        except zenoh.ZError as exc:
            raise ClientError(f"cannot reach a nasrem bridge at {endpoint}: {str(exc).split(' at ')[0]}") from None
        try:
            info = self._info(run)
        except Exception:
            self.session.close()
            raise
        self.run = str(info["run"])
        self.dof = int(info["dof"])
        self.commands_on = bool(info["commands"])
        self.prefix = f"nasrem/{self.run}"
        self.name = (name or f"{os.path.basename(sys.argv[0]) or 'python'}-{os.getpid()}").replace("/", "_")
        self._token = self.session.liveliness().declare_token(f"{self.prefix}/client/{self.name}")
        # Command statuses as the bridge publishes them: waiting is on these, not on queries.
        self._statuses: dict[int, tuple[str, str]] = {}
        self._changed = threading.Condition()
        # (Called on Zenoh's own thread, not a Python thread of its making, which would keep the
        # interpreter from exiting before atexit closes the session.)
        self._events_sub = self.session.declare_subscriber(
            f"{self.prefix}/events", zenoh.handlers.Callback(self._on_event, indirect=False)
        )
        self._closed = False
        atexit.register(self.close)  # a Zenoh session left open at the interpreter's exit can hang it

    def _info(self, run: str | None) -> dict[str, Any]:
        key = f"nasrem/{run or '*'}/query/info"
        infos = []
        for reply in self.session.get(key, timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                infos.append(loads(reply.ok.payload.to_bytes(), INFO_SCHEMA))
        if not infos:
            raise ClientError(f"no nasrem bridge answered at {self.endpoint} (is the run started with --bridge zenoh?)")
        if len(infos) > 1:
            raise ClientError(f"several runs answer at {self.endpoint}: {', '.join(i['run'] for i in infos)}; pick one")
        return infos[0]

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            f = loads(sample.payload.to_bytes(), RECORD_SCHEMA)["fields"]
        except SchemaMismatch:
            return
        with self._changed:
            self._statuses[int(f["command_id"])] = (
                STATUS_NAMES.get(CommandStatus(int(f["status"])), "?"),
                str(f["message"]),
            )
            self._changed.notify_all()

    # ---- state and records --------------------------------------------------------------------------
    def _get(self, key: str, timeout: float = QUERY_TIMEOUT_S) -> bytes:
        for reply in self.session.get(key, timeout=timeout):
            if reply.ok is not None:
                return bytes(reply.ok.payload.to_bytes())
            raise ClientError(f"{key}: {_error_text(reply)}")
        raise ClientError(f"no answer from the bridge for {key} within {timeout:g} s")

    def read(self, record: str) -> np.ndarray:
        """Record ``record``'s newest value (any record of the run)."""
        doc = loads(self._get(f"{self.prefix}/query/get/{record}"), RECORD_SCHEMA)
        return _as_array(doc["fields"])

    def state(self) -> ArmState:
        js, cmd, sp, pr, st = (
            self.read(r) for r in ("sp.joint_state", "td.command", "td.setpoint", "td.progress", "l2.state")
        )
        from nasrem.interfaces.vocabulary import NO_SLOT, HoldReason, Mode

        return ArmState(
            tick=int(js["src_tick"]),
            q=np.array(js["q"], dtype=float),
            qd=np.array(js["qd"], dtype=float),
            q_d=np.array(sp["q_d"], dtype=float),
            tau=np.array(cmd["tau"], dtype=float),
            mode=Mode(int(cmd["mode"])).name.lower(),
            hold_reason=HoldReason(int(cmd["hold_reason"])).name.lower(),
            plan_time_s=float(sp["plan_time_s"]),
            active_command=int(pr["active_id"]),
            lease_holder=st["lease_name"].item().decode() if int(st["lease_slot"]) != NO_SLOT else "",
        )

    def inspect(self) -> str:
        """``nasrem inspect``'s text of the run."""
        for reply in self.session.get(f"{self.prefix}/query/inspect", timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                return str(reply.ok.payload.to_string())
        raise ClientError("no answer from the bridge for inspect")

    def subscribe(self, record: str, rate_hz: float = 100.0) -> Iterator[np.ndarray]:
        """Values of ``record`` as the bridge publishes them (``bridge.records`` says which and how often),
        at most ``rate_hz`` a second."""
        inbox: queue.Queue[bytes] = queue.Queue(maxsize=1024)

        def on_sample(sample: zenoh.Sample) -> None:
            with_room = inbox.qsize() < 1023
            if with_room:
                inbox.put_nowait(bytes(sample.payload.to_bytes()))

        sub = self.session.declare_subscriber(
            f"{self.prefix}/rec/{record}", zenoh.handlers.Callback(on_sample, indirect=False)
        )
        period, next_t = 1.0 / rate_hz, 0.0
        try:
            while True:
                payload = inbox.get()
                now = time.monotonic()
                if now < next_t:
                    continue
                next_t = now + period
                yield _as_array(loads(payload, RECORD_SCHEMA)["fields"])
        finally:
            sub.undeclare()

    # ---- commands -----------------------------------------------------------------------------------
    def _command(self, kind: str, **args: Any) -> dict[str, Any]:
        payload = dumps(command_request(self.name, kind, **args))
        for reply in self.session.get(f"{self.prefix}/query/command", payload=payload, timeout=ANSWER_TIMEOUT_S):
            if reply.ok is not None:
                return loads(reply.ok.payload.to_bytes(), COMMAND_SCHEMA)
            raise ClientError(f"the bridge refused the query: {_error_text(reply)}")
        raise ClientError(f"no answer from the bridge at {self.endpoint} within {ANSWER_TIMEOUT_S:g} s")

    def move_joints(
        self, q: Any, duration: float | None = None, speed: float | None = None, blend: bool = False
    ) -> RemoteCommand:
        q = np.asarray(q, dtype=float)
        return RemoteCommand(self, self._command("move_joints", q=q, duration=duration, speed=speed, blend=blend))

    def move_pose(
        self,
        T: Any,
        duration: float | None = None,
        frame: str = "world",
        speed: float | None = None,
        blend: bool = False,
    ) -> RemoteCommand:
        T = np.asarray(T, dtype=float)
        args = {"T": T, "duration": duration, "frame": frame, "speed": speed, "blend": blend}
        return RemoteCommand(self, self._command("move_pose", **args))

    def move_waypoints(self, points: Any, durations: Any, blend: bool = False) -> RemoteCommand:
        points, durations = np.asarray(points, dtype=float), np.asarray(durations, dtype=float)
        return RemoteCommand(self, self._command("move_waypoints", points=points, durations=durations, blend=blend))

    def force_segment(self, **values: Any) -> RemoteCommand:
        """A force segment from where the plan ends (:meth:`nasrem.client.local.Arm.force_segment`)."""
        plain = {k: np.asarray(v, dtype=float).tolist() for k, v in values.items()}
        return RemoteCommand(self, self._command("force_segment", values=plain))

    def _simple(self, kind: str, **args: Any) -> str:
        a = self._command(kind, **args)
        return str(a["message"]) if a["status"] not in ("rejected", "error") else f"{a['status']}: {a['message']}"

    def hold(self) -> str:
        return self._simple("hold")

    def resume(self) -> str:
        return self._simple("resume")

    def abort(self) -> str:
        return self._simple("abort")

    def take_lease(self, take_over: bool = False) -> str:
        return self._simple("take_lease", take_over=take_over)

    def release(self) -> str:
        return self._simple("release")

    def set(self, key: str, value: Any, timeout: float = 5.0) -> str:
        import json

        text = value if isinstance(value, str) else json.dumps(value)
        a = self._command("set", key=key, value=text, timeout=timeout)
        return f"{a['status']}: {a['message']}"

    def input_device(self) -> RemoteInputDevice:
        """Take the run's input device (``operator.input: remote``): :mod:`nasrem.bridge.remote_device`.
        Raises :class:`~nasrem.bridge.remote_device.DeviceRefused` with the bridge's reason."""
        from nasrem.bridge.remote_device import RemoteInputDevice

        return RemoteInputDevice(self)

    # ---- teardown -----------------------------------------------------------------------------------
    def close(self) -> None:
        """End the session: the token vanishes, and the bridge gives back this client's slot and lease."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        try:
            self._events_sub.undeclare()
            self._token.undeclare()
        finally:
            self.session.close()

    def __enter__(self) -> RemoteArm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
