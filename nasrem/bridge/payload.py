"""What the Zenoh bridge puts on the wire: JSON documents with a schema version (docs/bridge.md).

Every payload is UTF-8 JSON with Zenoh's encoding ``application/json`` and the schema in the
encoding's schema field (``application/json;nasrem.record/1``); the document carries it too, as
``"schema"``. A program that is not nasrem decodes a record with any JSON parser:

- a record (``nasrem/<run>/rec/<record>``, ``.../query/get/<record>``), schema ``nasrem.record/1``::

    {"schema": "nasrem.record/1", "run": "...", "record": "sp.joint_state",
     "seq": 1234, "cycle": 617, "t_ns": 123456789, "status": "ok",
     "fields": {"q": [0.0, -0.5, ...], "src_tick": 617, ...}}

  ``fields`` holds every field of the record by its name in :mod:`nasrem.interfaces.records`: numbers
  as JSON numbers (NaN as null), arrays as nested lists, byte strings as text.
- a remote input device's value (``nasrem/<run>/device``), schema ``nasrem.device/1``: see
  :func:`device_sample` and :mod:`nasrem.bridge.device`;
- a command and its answer (``nasrem/<run>/query/command``), schema ``nasrem.command/1``: see
  :func:`command_request` and the bridge's :meth:`~nasrem.bridge.server.Bridge.on_command`.

A reader of another major version is refused with both versions named (:func:`check_schema`).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import zenoh

from nasrem.gds.status import Status

RECORD_SCHEMA = "nasrem.record/1"
COMMAND_SCHEMA = "nasrem.command/1"
INFO_SCHEMA = "nasrem.info/1"
DEVICE_SCHEMA = "nasrem.device/1"


class SchemaMismatch(ValueError):
    """A payload of a schema this side does not speak."""


def encoding(schema: str) -> zenoh.Encoding:
    return zenoh.Encoding.APPLICATION_JSON.with_schema(schema)


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return _plain(x.item()) if x.ndim == 0 else [_plain(v) for v in x.tolist()]
    if isinstance(x, list):
        return [_plain(v) for v in x]
    if isinstance(x, bytes):
        return x.decode("utf-8", "replace").rstrip("\0")
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _plain(x.item())
    return x


def record_document(run: str, record: str, value: np.ndarray, seq: int, cycle: int, t_ns: int, status: int) -> dict:
    """The JSON document of one record value (see the module docstring)."""
    fields = {name: _plain(value[name]) for name in value.dtype.names or ()}
    return {
        "schema": RECORD_SCHEMA,
        "run": run,
        "record": record,
        "seq": int(seq),
        "cycle": int(cycle),
        "t_ns": int(t_ns),
        "status": Status.name_of(int(status)).lower(),
        "fields": fields,
    }


def dumps(doc: dict) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


def check_schema(doc: Any, expected: str) -> dict:
    """``doc`` if it is a document of ``expected``'s family and major version; SchemaMismatch naming both."""
    if not isinstance(doc, dict) or "schema" not in doc:
        raise SchemaMismatch(f"not a nasrem payload (no schema; expected {expected})")
    got = str(doc["schema"])
    if got != expected:
        raise SchemaMismatch(f"the peer speaks {got}, this side {expected}: use the same nasrem version on both")
    return doc


def loads(payload: bytes | str, expected: str) -> dict:
    try:
        doc = json.loads(payload)
    except (ValueError, TypeError) as exc:
        raise SchemaMismatch(f"not JSON ({exc}); expected {expected}") from None
    return check_schema(doc, expected)


def command_request(client: str, kind: str, **args: Any) -> dict:
    """A command to send to ``nasrem/<run>/query/command``: ``kind`` one of ``move_joints``, ``move_pose``,
    ``move_waypoints``, ``force_segment`` (``values``: a mapping of td.force keys), ``hold``, ``resume``,
    ``abort``, ``take_lease``, ``release``, ``set``, ``status``
    (``id``: a command's status now), with its arguments (arrays as lists)."""
    return {"schema": COMMAND_SCHEMA, "client": client, "kind": kind, "args": _plain(args)}


def device_sample(client: str, seq: int, offset: Any, press_n: float, engaged: bool = True) -> dict:
    """A remote input device's value for ``nasrem/<run>/device``: ``offset`` the 6 displacements from where
    the device was engaged in C_o [m, rad], ``press_n`` the press force [N], ``seq`` the value's number
    (a heartbeat repeats it)."""
    return {
        "schema": DEVICE_SCHEMA,
        "client": client,
        "seq": int(seq),
        "offset": _plain(np.asarray(offset, dtype=float)),
        "press_n": float(press_n),
        "engaged": bool(engaged),
    }
