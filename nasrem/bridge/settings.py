"""The bridge's Zenoh sessions from the run configuration's ``bridge`` section, and who may command.

The bridge is a door into a machine that moves, so by default it listens on loopback only and is
read-only (state, subscriptions, inspect). Commands and sets over Zenoh need ``bridge.commands: true``;
with commands on, a listen endpoint other than loopback also needs Zenoh's own authentication
(``bridge.auth``: user/password, or TLS with client certificates through ``bridge.zenoh``) and
access-control rules (``bridge.access_control``, Zenoh's ``access_control`` section with ``enabled:
true``), or the run refuses to start (:func:`check_bridge`, a ConfigError naming ``bridge.listen``).
"""

from __future__ import annotations

import json
from typing import Any

import zenoh

from nasrem.errors import ConfigError

LOOPBACK = {"127.0.0.1", "localhost", "::1"}
#: How long [ms] a remote client waits to reach the bridge before giving up.
CONNECT_TIMEOUT_MS = 3000


def endpoint_host(endpoint: str) -> str:
    """The host of a Zenoh endpoint: ``tcp/127.0.0.1:7447`` -> ``127.0.0.1``, ``tcp/[::1]:7447`` -> ``::1``."""
    rest = endpoint.split("/", 1)[1] if "/" in endpoint else endpoint
    rest = rest.split("#", 1)[0]
    if rest.startswith("["):
        return rest[1:].split("]", 1)[0]
    return rest.rsplit(":", 1)[0]


def _endpoints(bridge: dict[str, Any], key: str) -> list[str]:
    value = bridge[key]
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(e, str) and "/" in e for e in value):
        raise ConfigError(f"bridge.{key}", f"expected a list of Zenoh endpoints like tcp/127.0.0.1:7447, got {value!r}")
    return value


def _tls_with_client_certificates(bridge: dict[str, Any]) -> bool:
    extra = bridge["zenoh"] or {}
    return bool(extra.get("transport/link/tls/enable_mtls")) and any(
        endpoint.startswith("tls/") for endpoint in _endpoints(bridge, "listen")
    )


def check_bridge(bridge: dict[str, Any]) -> None:
    """Refuse a bridge that would let anyone on the network command the arm (see the module docstring)."""
    listen = _endpoints(bridge, "listen")
    _endpoints(bridge, "connect")
    records = bridge["records"]
    if not isinstance(records, dict) or not all(isinstance(v, int | float) and v > 0 for v in records.values()):
        raise ConfigError("bridge.records", f"expected {{record: rate_hz}} with positive rates, got {records!r}")
    if not isinstance(bridge["zenoh"] or {}, dict):
        raise ConfigError("bridge.zenoh", "expected a mapping of Zenoh configuration paths to values")
    exposed = [e for e in listen if endpoint_host(e) not in LOOPBACK]
    if not exposed or not bridge["commands"]:
        return
    auth = bridge["auth"]
    authenticated = bool(auth["dictionary_file"]) or _tls_with_client_certificates(bridge)
    acl = bridge["access_control"]
    controlled = isinstance(acl, dict) and acl.get("enabled") is True
    if not (authenticated and controlled):
        missing = [
            *([] if authenticated else ["authentication (bridge.auth.dictionary_file, or TLS with enable_mtls)"]),
            *([] if controlled else ["access-control rules (bridge.access_control with enabled: true)"]),
        ]
        raise ConfigError(
            "bridge.listen",
            f"{', '.join(exposed)} is not loopback and bridge.commands is true: anyone who reaches it could move "
            f"the arm; configure {' and '.join(missing)}, or listen on tcp/127.0.0.1 only",
        )


def _config(mode: str, listen: list[str], connect: list[str]) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    # Only the endpoints configured: no multicast discovery of (or by) whatever else is on the network.
    conf.insert_json5("scouting/multicast/enabled", "false")
    # No Zenoh shared memory: the payloads are small, and its segments were left behind in /dev/shm.
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


def server_config(bridge: dict[str, Any]) -> zenoh.Config:
    """The bridge's own session: a peer listening on ``bridge.listen``, with its authentication and
    access control."""
    conf = _config("peer", _endpoints(bridge, "listen"), _endpoints(bridge, "connect"))
    auth = bridge["auth"]
    if auth["dictionary_file"]:
        usrpwd = {"dictionary_file": auth["dictionary_file"]}
        if auth["user"]:
            usrpwd.update(user=auth["user"], password=auth["password"] or "")
        conf.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
    if isinstance(bridge["access_control"], dict):
        conf.insert_json5("access_control", json.dumps(bridge["access_control"]))
    for path, value in (bridge["zenoh"] or {}).items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def client_config(endpoint: str, user: str | None = None, password: str | None = None) -> zenoh.Config:
    """A remote client's session: a peer that connects to the bridge's endpoint only (and fails to open
    when it cannot: wrong credentials, nothing listening)."""
    conf = _config("peer", [], [endpoint])
    conf.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
    conf.insert_json5("connect/exit_on_failure", "true")
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password or ""}))
    return conf
