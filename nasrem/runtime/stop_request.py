"""Asking a live run to stop, from another process: ``nasrem stop`` and ``nasrem teleop``'s stop key.

The run's supervisor (the segment's creator) is signalled: SIGUSR1 for a controlled stop, SIGUSR2 for
one at once (:mod:`nasrem.run.stopping` says what the run then does), and the caller waits until the
run's segment is gone.
"""

from __future__ import annotations

import os
import signal
import time

from nasrem.errors import GdsError, UsageError
from nasrem.gds.cleanup import list_segments


def request_stop(segment: str | None, now: bool = False, wait_s: float = 30.0) -> str:
    """Ask the run of ``segment`` (default: the only live run) to stop; wait until it has. Returns a line
    saying what happened. GdsError when there is no such run, or it did not stop in time."""
    live = [s for s in list_segments() if s.alive and s.header is not None]
    if segment:
        live = [s for s in live if segment in (s.name, s.header and s.header.run_id)]
        if not live:
            raise GdsError(f"no live run {segment!r} (see 'nasrem inspect' for the list)")
    if not live:
        raise GdsError("no running nasrem system found")
    if len(live) > 1:
        raise UsageError(f"several runs are live ({', '.join(s.name for s in live)}); name one: nasrem stop RUN")
    run = live[0]
    assert run.header is not None
    pid = run.header.creator_pid
    os.kill(pid, signal.SIGUSR2 if now else signal.SIGUSR1)
    t_end = time.monotonic() + wait_s
    while time.monotonic() < t_end:
        if not os.path.exists(run.path):
            return f"run {run.header.run_id} stopped ({'held at once' if now else 'controlled stop'})"
        time.sleep(0.05)
    raise GdsError(f"run {run.header.run_id} (supervisor pid {pid}) did not stop within {wait_s:g} s")
