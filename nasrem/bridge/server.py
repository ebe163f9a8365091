"""The Zenoh bridge: a run's records, inspection and command interface for other machines.

A process outside the servo chain (``nasrem bridge``, or ``nasrem run CONFIG --bridge zenoh``, which
starts it beside the node set). It reads the run's records through its own read handle and never
writes one the chain reads: the chain never waits for it. Its Zenoh session (:mod:`nasrem.bridge.settings`):

=====================================  ===========  ==========================================================
key expression                         kind         what
=====================================  ===========  ==========================================================
``nasrem/<run>/rec/<record>``          publication  each record of ``bridge.records`` at its rate, when it changed
``nasrem/<run>/events``                publication  every status of every command (``hist.l2``'s events, as records)
``nasrem/<run>/query/info``            queryable    the run id, DOF, records published, schema versions, commands on
``nasrem/<run>/query/get/<record>``    queryable    any record's newest value
``nasrem/<run>/query/inspect``         queryable    ``nasrem inspect``'s text
``nasrem/<run>/query/command``         queryable    a command, set or lease, or the remote input device's
                                                    (``take_device``; refused unless ``bridge.commands``)
``nasrem/<run>/device``                subscriber   the remote input device's values (:mod:`nasrem.bridge.device`)
``nasrem/<run>/alive/<node>``          liveliness   one token per running node of the run (and ``bridge``)
``nasrem/<run>/client/<name>``         liveliness   declared by each remote client; when it vanishes, its
                                                    slot and lease are given back
=====================================  ===========  ==========================================================

Payloads: :mod:`nasrem.bridge.payload`. A remote client commands through a local client slot the
bridge holds for it (:class:`nasrem.client.local.Arm`), so its commands get the same checks, statuses
and lease as a local program's. With ``operator.input: remote`` the bridge is the one writer of
``op.device`` and relays one remote input device (:class:`~nasrem.bridge.device.RemoteDevice`): it is
the only record the bridge writes that a node reads, and the operator node watches it as it watches a
local ``nasrem teleop``'s.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from nasrem.bridge.device import RemoteDevice
from nasrem.bridge.payload import (
    COMMAND_SCHEMA,
    DEVICE_SCHEMA,
    INFO_SCHEMA,
    RECORD_SCHEMA,
    SchemaMismatch,
    dumps,
    encoding,
    loads,
    record_document,
)
from nasrem.bridge.settings import server_config
from nasrem.client.local import PREFIX, Arm, ClientError, Command
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.inspect import snapshot_text
from nasrem.gds.status import Status
from nasrem.interfaces.vocabulary import FINAL_STATUSES, STATUS_NAMES, CommandStatus

#: How often [s] the liveliness tokens of the run's nodes are brought up to date.
TOKEN_REFRESH_S = 0.5
READ_ONLY = (
    "the bridge is read-only (bridge.commands: false): commands, sets and a remote input device over Zenoh are refused"
)


class Bridge:
    """The bridge of one run (see the module docstring). ``bridge``: the run config's ``bridge`` section."""

    def __init__(self, segment: str, bridge: dict[str, Any], log: Callable[[str], None] = print) -> None:
        self.segment = segment
        self.run = segment[len(PREFIX) :] if segment.startswith(PREFIX) else segment
        self.settings = bridge
        self.log = log
        self.commands_on = bool(bridge["commands"])
        self.gds = GlobalDataSystem.attach_any(segment, process="bridge")
        self.dof = int(self.gds.layout.record("sp.joint_state").dtype["q"].shape[0])
        self.session = zenoh.open(server_config(bridge))
        self.prefix = f"nasrem/{self.run}"
        self._lock = threading.Lock()
        self.clients: dict[str, Arm] = {}
        self.commands: dict[tuple[str, int], Command] = {}
        self.published = 0
        self._feeds = [_Feed(self, record, float(rate)) for record, rate in bridge["records"].items()]
        self.device = RemoteDevice(self.gds, float(bridge["device_timeout_s"]), log)  # (before any query comes)
        s = self.session
        self._queryables = [
            s.declare_queryable(f"{self.prefix}/query/info", self._on_info),
            s.declare_queryable(f"{self.prefix}/query/inspect", self._on_inspect),
            s.declare_queryable(f"{self.prefix}/query/get/**", self._on_get),
        ]
        # Commands can wait for the run's answer (a pose goal's checks): served on a thread of their own.
        self._command_queries = s.declare_queryable(f"{self.prefix}/query/command")
        self._command_thread = threading.Thread(target=self._serve_commands, name="bridge-commands", daemon=True)
        self._command_thread.start()
        self._device_sub = s.declare_subscriber(f"{self.prefix}/device", self._on_device_sample)
        self._client_watch = s.liveliness().declare_subscriber(f"{self.prefix}/client/**", self._on_client_liveliness)
        self._tokens: dict[str, Any] = {"bridge": s.liveliness().declare_token(f"{self.prefix}/alive/bridge")}
        # Every command's status events as they come (hist.l2): a remote client waits on them, not by polling.
        self._events = self.gds.ring_reader("hist.l2", start="now")
        self._events_buf = self._events.new_buffer(256)
        self._events_pub = s.declare_publisher(f"{self.prefix}/events", encoding=encoding(RECORD_SCHEMA))
        self._next_tokens = 0.0

    # ---- publications ---------------------------------------------------------------------------------
    def step(self, now: float | None = None) -> None:
        """Publish every record that is due and changed; keep the nodes' tokens current."""
        now = time.monotonic() if now is None else now
        self.device.check()
        for feed in self._feeds:
            if feed.listened and now >= feed.due:
                feed.due = max(feed.due + feed.period, now)
                self.published += feed.publish_if_changed()
        n, _ = self._events.read_new(self._events_buf)
        for e in self._events_buf[:n]:
            doc = record_document(self.run, "hist.l2", e, 0, int(e["tick"]), 0, 0)
            self._events_pub.put(dumps(doc))
        if now >= self._next_tokens:
            self._next_tokens = now + TOKEN_REFRESH_S
            self._refresh_tokens()

    def _refresh_tokens(self) -> None:
        """A liveliness token for each node whose statistics say it is running (and not for the others)."""
        from nasrem.runtime.stats import NodeState, stats_record_name

        names = [n[len("stats.") :] for n in self.gds.layout.names if n.startswith("stats.")]
        for node in names:
            reader = self.gds.reader(stats_record_name(node))
            v = reader.new_value()
            meta = reader.read(v)
            running = bool(meta.seq) and int(v["state"]) == NodeState.RUNNING
            token = self._tokens.get(node)
            if running and token is None:
                self._tokens[node] = self.session.liveliness().declare_token(f"{self.prefix}/alive/{node}")
            elif not running and token is not None:
                token.undeclare()
                del self._tokens[node]
            reader.close()

    # ---- queries ----------------------------------------------------------------------------------------
    def _on_info(self, query: zenoh.Query) -> None:
        doc = {
            "schema": INFO_SCHEMA,
            "run": self.run,
            "dof": self.dof,
            "records": list(self.settings["records"]),
            "commands": self.commands_on,
            "record_schema": RECORD_SCHEMA,
            "command_schema": COMMAND_SCHEMA,
        }
        query.reply(f"{self.prefix}/query/info", dumps(doc), encoding=encoding(INFO_SCHEMA))

    def _on_inspect(self, query: zenoh.Query) -> None:
        query.reply(f"{self.prefix}/query/inspect", snapshot_text(self.gds), encoding=zenoh.Encoding.TEXT_PLAIN)

    def _on_get(self, query: zenoh.Query) -> None:
        record = str(query.key_expr)[len(f"{self.prefix}/query/get/") :]
        if not self.gds.layout.has(record) or self.gds.layout.area(record).kind != "record":
            query.reply_err(f"no record {record!r} in run {self.run}")
            return
        reader = self.gds.reader(record)
        value = reader.new_value()
        meta = reader.read(value)
        reader.close()
        doc = record_document(self.run, record, value, meta.seq, meta.cycle, meta.t_ns, meta.status)
        query.reply(f"{self.prefix}/query/get/{record}", dumps(doc), encoding=encoding(RECORD_SCHEMA))

    def _serve_commands(self) -> None:
        for query in self._command_queries:
            try:
                answer = self.on_command(query.payload.to_bytes() if query.payload is not None else b"")
            except Exception as exc:  # a bad command must not end the bridge
                answer = {"status": "error", "id": 0, "message": f"{type(exc).__name__}: {exc}"}
            try:
                doc = dumps({"schema": COMMAND_SCHEMA, **answer})
                query.reply(f"{self.prefix}/query/command", doc, encoding=encoding(COMMAND_SCHEMA))
            finally:
                query.drop()  # the end of the replies: the asking side's get returns now, not at its timeout

    def on_command(self, payload: bytes) -> dict[str, Any]:
        """A remote command's answer: ``{"status": accepted | rejected | ok | error | done | ..., "id",
        "message"}``. Refused when the bridge is read-only; carried out through the client's own slot."""
        try:
            doc = loads(payload, COMMAND_SCHEMA)
        except SchemaMismatch as exc:
            return {"status": "rejected", "id": 0, "message": str(exc)}
        kind, args, client = str(doc["kind"]), dict(doc.get("args") or {}), str(doc.get("client") or "remote")
        if kind == "status":
            return self._status(client, int(args.get("id", 0)))
        if not self.commands_on:
            return {"status": "rejected", "id": 0, "message": READ_ONLY}
        if kind in ("take_device", "release_device"):
            status, message = self.device.take(client) if kind == "take_device" else self.device.release(client)
            return {"status": status, "id": 0, "message": message}
        try:
            arm = self._arm_of(client)
        except ClientError as exc:
            return {"status": "rejected", "id": 0, "message": str(exc)}
        if kind == "set":
            code, message = arm.set_request(str(args["key"]), str(args["value"]), float(args.get("timeout", 5.0)))
            return {"status": Status.name_of(code).lower(), "id": 0, "message": message}
        if kind in ("hold", "resume", "abort", "take_lease", "release"):
            method = getattr(arm, kind)
            text = method(bool(args.get("take_over", False))) if kind == "take_lease" else method()
            return {"status": text.split(":", 1)[0], "id": 0, "message": text}
        duration, speed, blend = args.get("duration"), args.get("speed"), bool(args.get("blend", False))
        if kind == "move_joints":
            cmd = arm.move_joints(np.asarray(args["q"], dtype=float), duration, speed, blend)
        elif kind == "move_pose":
            frame = str(args.get("frame", "world"))
            cmd = arm.move_pose(np.asarray(args["T"], dtype=float), duration, frame, speed, blend)
        elif kind == "move_waypoints":
            points, durations = np.asarray(args["points"], dtype=float), np.asarray(args["durations"], dtype=float)
            cmd = arm.move_waypoints(points, durations, blend)
        elif kind == "force_segment":
            values = args.get("values", {})
            if not isinstance(values, dict):
                return {"status": "rejected", "id": 0, "message": f"force_segment values: a mapping, got {values!r}"}
            try:
                cmd = arm.force_segment(**values)
            except (ValueError, TypeError) as exc:
                return {"status": "rejected", "id": 0, "message": f"force_segment values: {exc}"}
        else:
            return {"status": "rejected", "id": 0, "message": f"unknown command kind {kind!r}"}
        with self._lock:
            self.commands[(client, cmd.id)] = cmd
        status = cmd.status
        return {"status": status.split(":", 1)[0], "id": cmd.id, "message": cmd.message}

    def _status(self, client: str, command_id: int) -> dict[str, Any]:
        with self._lock:
            cmd = self.commands.get((client, command_id))
        if cmd is None:
            return {"status": "rejected", "id": command_id, "message": f"no command {command_id} of {client}"}
        text = cmd.status
        name = text.split(":", 1)[0]
        return {"status": name, "id": command_id, "message": cmd.message, "final": name in _FINAL_NAMES}

    def _arm_of(self, client: str) -> Arm:
        with self._lock:
            arm = self.clients.get(client)
            if arm is None:
                arm = self.clients[client] = Arm(self.segment, name=f"{client} (zenoh)")
            return arm

    def _on_client_liveliness(self, sample: zenoh.Sample) -> None:
        """A remote client's token vanished (it ended, or its session was lost): give back its slot, and
        with it the lease; an accepted move goes on to its end and is reported."""
        if sample.kind != zenoh.SampleKind.DELETE:
            return
        client = str(sample.key_expr).rsplit("/client/", 1)[-1]
        self.device.on_client_gone(client)  # first: a remote device holds within the callback
        with self._lock:
            arm = self.clients.pop(client, None)
        if arm is not None:
            self.log(f"bridge: client {client} gone: its slot and lease are given back")
            arm.close()

    def _on_device_sample(self, sample: zenoh.Sample) -> None:
        try:
            doc = loads(sample.payload.to_bytes(), DEVICE_SCHEMA)
        except SchemaMismatch:
            return  # not a device value of this version: nothing is written
        if self.commands_on:
            self.device.on_sample(doc)

    # ---- the process ------------------------------------------------------------------------------------
    def serve(self, stop: Callable[[], bool], rate_hz: float) -> None:
        """Publish at ``rate_hz`` until ``stop()`` or the run ends (its creator gone)."""
        period = 1.0 / rate_hz
        next_t = time.monotonic()
        while not stop() and self.gds.creator_alive():
            self.step()
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.device.close()
        with self._lock:
            arms = list(self.clients.values())
            self.clients.clear()
        for arm in arms:
            with contextlib.suppress(Exception):
                arm.close()
        with contextlib.suppress(Exception):
            self.session.close()
        self.gds.close()


class _Feed:
    """One record published under ``nasrem/<run>/rec/<record>`` at most ``rate`` [Hz], when it changed,
    and only while a subscriber listens (Zenoh's matching status): nobody listening costs nothing."""

    def __init__(self, bridge: Bridge, record: str, rate: float) -> None:
        self.bridge = bridge
        self.record = record
        self.reader = bridge.gds.reader(record)
        self.value = self.reader.new_value()
        self.period = 1.0 / rate
        self.due = 0.0
        self.last_seq = 0
        self.pub = bridge.session.declare_publisher(f"{bridge.prefix}/rec/{record}", encoding=encoding(RECORD_SCHEMA))
        status: Any = self.pub.matching_status  # (typed as bool in zenoh's stubs; a MatchingStatus at run time)
        self.listened = bool(getattr(status, "matching", status))
        self._listener = self.pub.declare_matching_listener(zenoh.handlers.Callback(self._on_matching, indirect=False))

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self.listened = bool(status.matching)

    def publish_if_changed(self) -> int:
        seq = self.reader.seq()
        if seq == self.last_seq or seq & 1:
            return 0
        meta = self.reader.read(self.value)
        if not meta.consistent:
            return 0
        self.last_seq = meta.seq
        b = self.bridge
        self.pub.put(
            dumps(record_document(b.run, self.record, self.value, meta.seq, meta.cycle, meta.t_ns, meta.status))
        )
        return 1


_FINAL_NAMES = {STATUS_NAMES[CommandStatus(s)] for s in FINAL_STATUSES}
