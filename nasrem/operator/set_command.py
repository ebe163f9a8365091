"""``nasrem set KEY=VALUE``: change a parameter of a running system and print its status (§2).

Attaches to the running segment (the only live one, or ``--segment NAME``) as process ``cli``, writes
the request, and waits for the acknowledgement of the process that owns the key. Exit code 0 when it
was applied, 2 when it was refused (the message says why, as for a bad config), 1 when no answer came
within ``--timeout``.
"""

from __future__ import annotations

import argparse
import sys

from nasrem.errors import ConfigError, GdsError
from nasrem.gds.cleanup import list_segments
from nasrem.gds.status import Status
from nasrem.requests import ack_record_for, attach_as, send_request, wait_for_answer


def live_segment(name: str | None) -> str:
    """The segment to talk to: ``name``, or the only live run's; GdsError otherwise."""
    if name:
        return name
    live = [s for s in list_segments() if s.alive]
    if not live:
        raise GdsError("no running nasrem system found (start one with 'nasrem run CONFIG')")
    if len(live) > 1:
        raise GdsError(f"several runs are live ({', '.join(s.name for s in live)}); choose one with --segment")
    return live[0].name


def set_parameter(segment: str, key: str, value_text: str, timeout_s: float = 2.0) -> tuple[int, str]:
    """Send one change and wait for its answer: (Status code, message); NO_DATA on a timeout."""
    ack = ack_record_for(key)
    gds = attach_as(segment, "cli")
    try:
        rid = send_request(gds, key, value_text)
        answer = wait_for_answer(gds, ack, rid, timeout_s)
        if answer is None:
            return Status.NO_DATA, f"no answer from the owner of {key} within {timeout_s:g} s"
        return int(answer["status"]), answer["message"].item().decode("utf-8", "replace")
    finally:
        gds.close()


def cmd_set(args: argparse.Namespace) -> int:
    segment = live_segment(args.segment)
    worst = 0
    for item in args.assignments:
        if "=" not in item:
            raise ConfigError("set", f"expected KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        status, message = set_parameter(segment, key.strip(), value, args.timeout)
        print(f"{key.strip()}: {Status.name_of(status)}: {message}")
        code = 0 if status == Status.OK else (1 if status == Status.NO_DATA else 2)
        worst = max(worst, code)
    return worst


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("set", help="change parameters of a running system (td.*, sp.*, operator.*, obstacles)")
    p.add_argument("assignments", nargs="+", metavar="KEY=VALUE", help="dotted config key and YAML value")
    p.add_argument("--segment", help="the run's segment (default: the only live one)")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="wait this long for each answer [s]")
    p.set_defaults(func=cmd_set)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
