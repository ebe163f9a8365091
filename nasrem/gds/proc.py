"""Process identity helpers: start times from ``/proc`` so a reused pid is not mistaken for its creator."""

from __future__ import annotations

import os


def process_start_ticks(pid: int) -> int | None:
    """Start time of ``pid`` since boot [clock ticks] (field 22 of ``/proc/<pid>/stat``), or None.

    Together with the pid this identifies a process for the lifetime of the machine: a new process
    that happens to get the same pid has a different start time.
    """
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            data = f.read()
    except OSError:
        return None
    # The command name (field 2) may contain spaces and parentheses: split after the last ')'.
    end = data.rfind(b")")
    fields = data[end + 2 :].split()
    try:
        return int(fields[19])  # field 22 overall; fields[0] is field 3 (state)
    except (IndexError, ValueError):
        return None


def process_state(pid: int) -> str | None:
    """The one-letter state of ``pid`` (``R``, ``S``, ``T``, ``Z``...) from ``/proc``, or None if gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            data = f.read()
    except OSError:
        return None
    end = data.rfind(b")")
    fields = data[end + 2 :].split()
    return fields[0].decode() if fields else None


def process_alive(pid: int, start_ticks: int | None = None) -> bool:
    """Whether ``pid`` is a live (non-zombie) process, and, if ``start_ticks`` is given, the same one.

    A zombie counts as dead: it runs no code and holds no mapping; its parent simply has not reaped it.
    """
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, owned by someone else
    state = process_state(pid)
    if state is None or state in ("Z", "X"):
        return False
    return not (start_ticks is not None and process_start_ticks(pid) != start_ticks)
