"""``nasrem bridge``: the Zenoh bridge attached to a live run (``nasrem run CONFIG --bridge zenoh``
starts the same process beside the node set)."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from typing import Any

from nasrem.config import load_config
from nasrem.config.validation import validate_section
from nasrem.errors import ConfigError
from nasrem.runtime import rt


def bridge_settings(config: str | None, overrides: list[str]) -> dict[str, Any]:
    """The ``bridge`` section: a run config's (``config``) or the defaults, with ``--set bridge.*``."""
    if config is not None:
        return dict(load_config(config, overrides)["bridge"])
    data: dict[str, Any] = {}
    from nasrem.config import apply_override, parse_override

    for item in overrides:
        key, value = parse_override(item)
        if not key.startswith("bridge."):
            raise ConfigError(key, "without --config only bridge.* keys can be set")
        apply_override(data, key[len("bridge.") :], value)
    return validate_section("bridge", data)


def cmd_bridge(args: argparse.Namespace) -> int:
    from nasrem.bridge.server import Bridge
    from nasrem.bridge.settings import check_bridge
    from nasrem.operator.set_command import live_segment

    settings = json.loads(args.settings_json) if args.settings_json else bridge_settings(args.config, args.set)
    check_bridge(settings)
    segment = live_segment(args.segment)
    if settings["nice"]:  # beside the servo chain on the same cores: it yields to it (every thread)
        rt.lower_priority(os.getpriority(os.PRIO_PROCESS, 0) + int(settings["nice"]), idle=False)
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    signal.signal(signal.SIGINT, lambda *_: stopping.append(1))
    bridge = Bridge(segment, settings, log=lambda m: print(m, file=sys.stderr, flush=True))
    where = ", ".join(settings["listen"])
    access = "commands and sets accepted" if settings["commands"] else "read-only (bridge.commands: false)"
    print(f"nasrem bridge: run {bridge.run} on {where}, {access}", file=sys.stderr, flush=True)
    try:
        bridge.serve(lambda: bool(stopping), float(settings["rate_hz"]))
    finally:
        bridge.close()
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bridge",
        help="serve a live run over Zenoh (records, inspect, and commands with bridge.commands: true)",
        description="Publish a live run's records over Zenoh under nasrem/<run>/rec/<record>, answer inspect "
        "and get queries, and (with bridge.commands: true) take commands and sets through the run's Level-2 "
        "command interface. Default: loopback only, read-only.",
    )
    p.add_argument("--segment", help="the run's segment (default: the only live one)")
    p.add_argument("--config", help="take the bridge section of this run configuration")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="e.g. bridge.commands=true")
    p.add_argument("--settings-json", help=argparse.SUPPRESS)  # nasrem run --bridge: the validated section
    p.set_defaults(func=cmd_bridge)
