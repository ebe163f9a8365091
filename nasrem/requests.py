"""Run-time parameter changes through the global data system, each answered with a status (§2).

``nasrem set KEY=VALUE`` writes a request (``cmd.request``: id, dotted key, YAML value); the process that
owns the key applies it at its next cycle and answers on its own acknowledgement record with the
request id, a :class:`~nasrem.gds.status.Status` and a one-line message:

=====================================  ==============  ===========
keys                                   applied by      answer on
=====================================  ==============  ===========
``td.*`` (servo algorithm, C_z, gains)  executor        ``td.ack``
``sp.*`` (filter, comparators)          coordinator     ``wm.ack``
``operator.*`` (Op_algorithm, C_o, …)   operator        ``op.ack``
``obstacles``, ``prim.*``               prim            ``l2.ack``
=====================================  ==============  ===========

Values are validated against the same schema as the run configuration (:mod:`nasrem.config`), so a
bad value is refused with the same message a bad config gets, and the running system is unchanged.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from nasrem.config import SCHEMA, RobotFacts, apply_override, parse_override, validate
from nasrem.config.sections import RunSections, run_sections
from nasrem.errors import ConfigError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.record import RecordReader, RecordWriter
from nasrem.gds.status import Status
from nasrem.gds.views import LatestValue
from nasrem.interfaces.records import MESSAGE_BYTES

#: Which acknowledgement record answers a key, by its first dotted part.
OWNER_OF_PREFIX = {"td": "td.ack", "sp": "wm.ack", "operator": "op.ack", "obstacles": "l2.ack", "prim": "l2.ack"}
#: The process that writes each acknowledgement record (the owner of its keys).
ANSWERED_BY = {"td.ack": "executor", "wm.ack": "coordinator", "op.ack": "operator", "l2.ack": "prim"}
#: Keys that cannot change while the system runs (they shape processes or schedules).
FIXED_KEYS = ("robot", "clock", "servo", "plant", "wm", "duration_s")


def ack_record_for(key: str) -> str:
    """The acknowledgement record that will answer a change of ``key``; ConfigError if none can."""
    head = key.split(".", 1)[0].split("[", 1)[0]
    if head in FIXED_KEYS:
        raise ConfigError(key, f"cannot change while running ({head}.* fixes the processes); restart the run")
    if head not in OWNER_OF_PREFIX:
        raise ConfigError(key, f"no process owns this key; run-time keys start with {', '.join(OWNER_OF_PREFIX)}")
    return OWNER_OF_PREFIX[head]


def revalidate(cfg: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    """The config with ``key`` set to ``value`` and validated again (ConfigError names what is wrong)."""
    data = copy.deepcopy(cfg)
    # What loading and the node set derived (dof, robot_facts, source, overrides, start_q) is not part of
    # the schema: set aside, and kept where validation does not derive it again (no run-time key changes
    # the robot or the start configuration).
    derived = {k: data.pop(k) for k in list(data) if k not in SCHEMA}
    facts, dof = derived.get("robot_facts"), derived["dof"]
    apply_override(data, key, value)
    new = validate(data, robot_check=lambda name: RobotFacts.from_dict(facts) if facts else dof, initial=False)
    return {**derived, **new}


class RecordOpener(Protocol):
    """What opens records: a node's context (its declared ones) or the global data system."""

    def reader(self, record: str) -> RecordReader: ...

    def writer(self, record: str) -> RecordWriter: ...


class RequestInbox:
    """A node's view of ``cmd.request``: the new requests for the keys it owns, and its answers.

    The node declares ``cmd.request`` as a watch and its ack record as an output. ``document`` is the
    validated run configuration in force (the node config's ``document``): each change is validated
    against it as a whole, and the node is handed the typed sections of the result.
    """

    def __init__(self, opener: RecordOpener, ack_record: str, document: dict[str, Any]) -> None:
        self.requests = LatestValue(opener.reader("cmd.request"))
        self.ack = opener.writer(ack_record)
        self.ack_record = ack_record
        self.last_id = 0
        self.document = document

    def poll(self) -> tuple[int, str, Any] | None:
        """(request id, key, parsed value) of a new request for this node, else None."""
        if not self.requests.poll():
            return None
        r = self.requests.value
        rid = int(r["request_id"])
        if rid <= self.last_id:
            return None
        key = r["key"].item().decode("utf-8", "replace")
        try:
            if ack_record_for(key) != self.ack_record:
                return None
        except ConfigError:
            return None
        self.last_id = rid
        text = r["value"].item().decode("utf-8", "replace")
        try:
            _, value = parse_override(f"{key}={text}")
        except ConfigError as exc:
            self.answer(rid, Status.ERROR, str(exc), -1)
            return None
        return rid, key, value

    def serve(self, tick: int, apply: Callable[[RunSections, str, Any], str]) -> RunSections | None:
        """Handle one new request, if any: validate it against the document in force, call
        ``apply(new_sections, key, value)`` (which returns the success message, or raises ConfigError
        to refuse), answer, and return the sections now in force (None when nothing changed)."""
        req = self.poll()
        if req is None:
            return None
        rid, key, value = req
        try:
            new = revalidate(self.document, key, value)
            sections = run_sections(new)
            message = apply(sections, key, value)
        except ConfigError as exc:
            self.answer(rid, Status.ERROR, str(exc), tick)
            return None
        self.answer(rid, Status.OK, message, tick)
        self.document = new
        return sections

    def answer(self, request_id: int, status: int, message: str, tick: int) -> None:
        publish_ack(self.ack, request_id, status, message, tick)


def publish_ack(ack: RecordWriter, request_id: int, status: int, message: str, tick: int) -> None:
    """An acknowledgement record's answer (``*.ack``: request id, status, one-line message, tick)."""
    v = ack.value
    v["request_id"] = request_id
    v["status"] = status
    v["message"] = message.encode("utf-8", "replace")[: MESSAGE_BYTES - 1]
    v["tick"] = tick
    ack.publish(max(tick, -1), status)


def attach_as(segment: str, process: str) -> GlobalDataSystem:
    """Attach to a running segment for writing as ``process``, with the layout stored in the segment."""
    probe = GlobalDataSystem.attach_any(segment, process=process)
    layout = probe.layout
    probe.close()
    return GlobalDataSystem.attach(segment, layout, process=process)


def send_request(opener: RecordOpener, key: str, value_text: str, pid: int | None = None) -> int:
    """Write a request into ``cmd.request``; returns its id. Only its one writer may: the Level-2
    command interface (process ``l2``, which forwards every client's set, :mod:`nasrem.l2`), or in a
    replay or a single-process test, whoever attaches as ``l2`` there."""
    import os

    w = opener.writer("cmd.request")
    reader = opener.reader("cmd.request")
    current = reader.new_value()
    meta = reader.read(current)
    rid = (int(current["request_id"]) if meta.seq else 0) + 1
    v = w.value
    v["request_id"] = rid
    v["key"] = key.encode()
    v["value"] = value_text.encode()
    v["pid"] = os.getpid() if pid is None else pid
    w.publish(rid, Status.OK)
    return rid


def wait_for_answer(gds: GlobalDataSystem, ack_record: str, request_id: int, timeout_s: float) -> np.ndarray | None:
    """The acknowledgement of ``request_id``, or None after ``timeout_s``."""
    import time

    reader = gds.reader(ack_record)
    value = reader.new_value()
    deadline = time.monotonic() + timeout_s
    seq = 0
    while time.monotonic() < deadline:
        meta = reader.read(value)
        if meta.seq and int(value["request_id"]) == request_id:
            return value
        seq = reader.wait_newer(meta.seq if meta.seq else seq, min(0.05, max(deadline - time.monotonic(), 0.0)))
    return None
