"""The status line a run prints while it goes: cycle, tracking error, misses and health."""

from __future__ import annotations

import math
import sys
import time
from typing import Any

from nasrem.interfaces.vocabulary import overload_causes
from nasrem.run.goals import live_goals_missed
from nasrem.run.monitor import RunMonitor
from nasrem.runtime.supervisor import Health


class StatusLine:
    """A compact live status line: cycle, tracking error, misses, process health."""

    def __init__(
        self, mon: RunMonitor, interval_s: float, stream: Any = sys.stderr, goals: dict[str, Any] | None = None
    ) -> None:
        self.mon = mon
        self.goals = goals if goals is not None else mon.cfg.get("goals", {})
        self.realtime = mon.cfg.get("clock") == "realtime"
        self.interval_s = interval_s
        self.stream = stream
        self.tty = stream.isatty()
        self.next_t = 0.0
        self.events_shown = 0

    def _say_events(self) -> None:
        """The safety events, one line each as they happen (holds and brakes are said, not hidden);
        at most 5 per status interval so a flapping input cannot flood the terminal."""
        events = self.mon.events
        new = events[self.events_shown : self.events_shown + 5]
        for e in new:
            exceeded = f": {', '.join(e['exceeded'])} exceeded" if e.get("exceeded") else ""
            what = {
                "hold": f"executor HOLD ({e['reason']}{exceeded})",
                "resume": "executor resumed",
                "brake": "arm BRAKING (no fresh command: the drives' watchdog)",
                "release": "arm released the brake (fresh commands)",
                "stop": f"STOP asked by {e['reason']}: "
                + ("decelerating along the path, then hold" if e.get("kind") == "controlled" else "hold at once"),
            }[e["event"]]
            self.stream.write(("\n" if self.tty else "") + f"t {e['t_s']:.3f} s  {what}\n")
        self.events_shown += len(new)
        if len(events) > self.events_shown and len(new) == 5:
            skipped = len(events) - self.events_shown
            self.stream.write(f"  ... {skipped} more safety events (see the summary)\n")
            self.events_shown = len(events)

    def __call__(self, health: Health) -> None:
        self.mon.drain()
        self._say_events()
        now = time.monotonic()
        if now < self.next_t:
            return
        self.next_t = now + self.interval_s
        misses = sum(n.misses for n in health.nodes)
        dead = [n.name for n in health.nodes if not n.alive and n.state not in ("DONE", "STARTING")]
        ex = next((n for n in health.nodes if n.name == "executor"), None)
        ex_rate = ex.misses / ex.cycles if ex is not None and ex.cycles and self.realtime else None
        joint_max = self.mon.joint_err.max if self.mon.joint_err.count else None
        missed = live_goals_missed(self.goals, joint_max, ex_rate)
        if dead:
            verdict = "DOWN: " + ",".join(dead)
        elif self.mon.overload_now:
            verdict = "OVERLOAD: " + ",".join(overload_causes(self.mon.overload_now)) + " (holding)"
        elif missed:
            verdict = "GOALS MISSED: " + "; ".join(missed)
        else:
            verdict = "ok"
        err = self.mon.last_error_rad
        err_s = f"err {err * 1e3:.3f} mrad" if not math.isnan(err) else f"tool rms {_fmt_m(self.mon.cart_err.rms())}"
        line = (
            f"t {self.mon.last_tick / self.mon.rate_hz:6.2f} s  tick {self.mon.last_tick:7d}  {err_s}  "
            f"misses {misses} (all nodes)  holds {self.mon.hold_cycles}  {verdict}"
            + (f"  restarts {health.restarts_total}" if health.restarts_total else "")
        )
        if self.tty:
            self.stream.write("\r" + line.ljust(100)[:160])
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def finish(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _fmt_m(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e3:.2f} mm"
