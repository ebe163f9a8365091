"""``nasrem set KEY=VALUE``: change a parameter of a running system and print its status (§2).

Connects to the running system (the only live one, or ``--segment NAME``) as a client of its Level-2
command interface (:mod:`nasrem.client`), which forwards the request to ``cmd.request`` (one writer, so
two ``nasrem set`` at once do not race), and waits for the acknowledgement of the process that owns
the key. Exit codes (the highest
over the assignments):

- 0: applied;
- 2: refused (the message says why, as for a bad config), or not a run-time key;
- 3: no answer within ``--timeout``: the outcome is unknown, the owner may still apply the request
  (``nasrem inspect`` shows its acknowledgement record and the values in force);
- 1: no running system, or another runtime fault.
"""

from __future__ import annotations

import argparse
import sys

from nasrem.client.local import Arm
from nasrem.errors import ConfigError, GdsError
from nasrem.gds.cleanup import list_segments
from nasrem.gds.status import Status
from nasrem.requests import ack_record_for

#: Exit code when no answer came within the timeout (the request may still be applied).
EXIT_NO_ANSWER = 3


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
    """Send one change and wait for its answer: (Status code, message); NO_DATA when none came in time
    (the request stays in ``cmd.request``: its owner may still apply it)."""
    ack_record_for(key)  # a key no process owns is refused here, before connecting
    with Arm(segment, name="nasrem set") as arm:
        return arm.set_request(key, value_text, timeout_s)


def cmd_set(args: argparse.Namespace) -> int:
    segment = live_segment(args.segment)
    worst = 0
    for item in args.assignments:
        if "=" not in item:
            raise ConfigError("set", f"expected KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        status, message = set_parameter(segment, key.strip(), value, args.timeout)
        if status == Status.NO_DATA:
            print(f"{key.strip()}: NO ANSWER: {message}")
            worst = max(worst, EXIT_NO_ANSWER)
        else:
            print(f"{key.strip()}: {Status.name_of(status)}: {message}")
            worst = max(worst, 0 if status == Status.OK else 2)
    return worst


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "set",
        help="change parameters of a running system (td.*, sp.*, operator.*, obstacles)",
        epilog="exit codes: 0 applied, 2 refused, 3 no answer within --timeout (it may still be applied: "
        "check with nasrem inspect), 1 no running system",
    )
    p.add_argument("assignments", nargs="+", metavar="KEY=VALUE", help="dotted config key and YAML value")
    p.add_argument("--segment", help="the run's segment (default: the only live one)")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="wait this long for each answer [s]")
    p.set_defaults(func=cmd_set)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
