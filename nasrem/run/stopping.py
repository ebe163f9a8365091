"""Stopping a run on purpose: the arm comes to rest before the processes exit (the overload issue, item 7).

Every way of stopping reaches the run's supervisor as a signal, and the supervisor asks the executor
on ``run.stop``:

====================================  ==========  =============================================
how                                   signal      what the executor does
====================================  ==========  =============================================
Ctrl-C on ``nasrem run``              SIGINT      controlled stop
``nasrem stop [RUN]``, teleop's ``x``  SIGUSR1     controlled stop
``nasrem stop --now``                 SIGUSR2     hold at once
``kill``, the terminal closing        SIGTERM/HUP controlled stop
a second one of any of these          —           hold at once
====================================  ==========  =============================================

A **controlled stop** slows the plan's own time to rest along the path within the plan's peak
acceleration (:meth:`nasrem.td.plan_clock.PlanClock.stop`), then holds (gravity compensation with
damping); in teleoperation and shared control, where the operator drives the set point, it holds at
once. **Now** holds at once: the damping brakes the arm within its torque limits. The processes are
stopped once ``hist.servo`` shows the executor held for the stop (``HoldReason.STOPPED``), or after
the stop's own time plus :data:`STOP_GRACE_S` if it never does (a dead executor: the drives' watchdog
then brakes). Each request is a safety event of the run (``source`` supervisor, ``event`` stop).
"""

from __future__ import annotations

import argparse
import signal
import time
from typing import Any

from nasrem.config.sections import run_sections
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.interfaces.vocabulary import STOP_CONTROLLED, STOP_NOW
from nasrem.run.monitor import RunMonitor
from nasrem.runtime.stop_request import request_stop
from nasrem.td.plan_clock import controlled_stop_ticks
from nasrem.td.planner import make_trajectory

#: What each stop signal asks for, and how the event names it.
STOP_SIGNALS = {
    signal.SIGINT: ("Ctrl-C (SIGINT)", STOP_CONTROLLED),
    signal.SIGTERM: ("SIGTERM", STOP_CONTROLLED),
    signal.SIGHUP: ("SIGHUP (the terminal closed)", STOP_CONTROLLED),
    signal.SIGUSR1: ("nasrem stop", STOP_CONTROLLED),
    signal.SIGUSR2: ("nasrem stop --now", STOP_NOW),
}
#: How long after a stop's own deceleration the supervisor waits for the executor's hold [s].
STOP_GRACE_S = 2.0


def _asked(signum: int) -> tuple[str, int]:
    """(how the event names it, the STOP_* kind) of a stop signal."""
    sig = signal.Signals(signum)
    return STOP_SIGNALS.get(sig, (sig.name, STOP_CONTROLLED))


class ControlledStop:
    """The supervisor's :attr:`~nasrem.runtime.supervisor.Supervisor.controlled_stop` for a run."""

    def __init__(self, gds: GlobalDataSystem, mon: RunMonitor, cfg: dict[str, Any]) -> None:
        self.out = gds.writer("run.stop")
        self.mon = mon
        period_s = 1.0 / cfg["servo"]["rate_hz"]
        self.stop_s = controlled_stop_ticks(make_trajectory(run_sections(cfg).td.trajectory), period_s) * period_s
        self.kind = 0
        self.deadline = 0.0

    def __call__(self, signals: list[int]) -> bool:
        asked = [_asked(s) for s in signals]
        kind = STOP_NOW if len(signals) > 1 or any(k == STOP_NOW for _, k in asked) else STOP_CONTROLLED
        if kind > self.kind:
            self.kind = kind
            source, last_kind = asked[-1]
            if kind == STOP_NOW and last_kind != STOP_NOW:  # a controlled stop asked for a second time
                source += " again"
            v = self.out.value
            v["kind"] = kind
            v["source"] = source.encode()[:48]
            self.out.publish(0, Status.OK)
            self.mon.events.append(
                {
                    "tick": self.mon.last_tick,
                    "t_s": round(max(self.mon.last_tick, 0) / self.mon.rate_hz, 4),
                    "source": "supervisor",
                    "event": "stop",
                    "reason": source,
                    "kind": "controlled" if kind == STOP_CONTROLLED else "now",
                }
            )
            self.deadline = time.monotonic() + (self.stop_s if kind == STOP_CONTROLLED else 0.0) + STOP_GRACE_S
        return self.mon.stopped_tick is not None or time.monotonic() >= self.deadline


def cmd_stop(args: argparse.Namespace) -> int:
    print(request_stop(args.run, now=args.now, wait_s=args.timeout))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stop", help="stop a run: the arm decelerates along its path, then holds (--now: at once)")
    p.add_argument("run", nargs="?", help="the run id or segment name (default: the only live run)")
    p.add_argument("--now", action="store_true", help="hold at once instead of decelerating along the path")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S", help="how long to wait for the run to end [s]")
    p.set_defaults(func=cmd_stop)
