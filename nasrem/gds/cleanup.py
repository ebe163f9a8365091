"""Never leave shared memory behind: unlink owned segments at exit, find and remove orphans.

* The creator of a segment unlinks it on ``close()``; as a second line, every segment created by this
  process is also unlinked by an ``atexit`` hook and by :func:`unlink_owned` (which signal handlers
  call: it only makes ``shm_unlink`` system calls, no allocation-heavy work).
* A creator killed by ``kill -9`` runs none of that. Its segment stays in ``/dev/shm`` with the
  creator's pid and start time in the header; :func:`find_orphans` lists the segments whose creator
  is gone (no such pid, a zombie, or a different process with the same pid), and
  :func:`clean_orphans` removes them (``nasrem run`` and ``nasrem clean`` call it). Both tolerate
  truncated or garbage files: those are orphans only once older than a grace period, so a segment
  being created right now is left alone.
"""

from __future__ import annotations

import _posixshmem
import atexit
import contextlib
import os
import signal
import time
from collections.abc import Iterable
from dataclasses import dataclass
from types import FrameType
from typing import Any

from nasrem.errors import GdsError
from nasrem.gds.layout import HEADER_SIZE
from nasrem.gds.proc import process_alive
from nasrem.gds.segment import PREFIX, SHM_DIR, HeaderInfo, decode_header

_owned: dict[str, int] = {}  # segment name -> pid of the creating process
_atexit_installed = False


def register_owned(name: str) -> None:
    """Remember that this process created ``name`` (unlinked at exit if still there)."""
    global _atexit_installed
    _owned[name] = os.getpid()
    if not _atexit_installed:
        atexit.register(unlink_owned)
        _atexit_installed = True


def forget_owned(name: str) -> None:
    """The segment was unlinked normally."""
    _owned.pop(name, None)


def unlink_owned() -> list[str]:
    """Unlink every segment this process created and has not closed; returns their names.

    Safe to call from a signal handler or at exit. A child started with ``fork`` inherits the set
    but not the ownership, so it only unlinks in the process that created the segments.
    """
    done = []
    me = os.getpid()
    for name, pid in list(_owned.items()):
        if pid != me:
            continue
        with contextlib.suppress(OSError):
            _posixshmem.shm_unlink("/" + name)
        done.append(name)
        _owned.pop(name, None)
    return done


_previous_handlers: dict[int, Any] = {}


def _unlink_and_chain(signum: int, frame: FrameType | None) -> None:
    unlink_owned()
    previous = _previous_handlers.get(signum, signal.SIG_DFL)
    if callable(previous):
        previous(signum, frame)
        return
    if previous == signal.SIG_IGN:
        return
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)  # die of the signal as if we had not been here


def unlink_on_signals(signals: Iterable[int] = (signal.SIGTERM, signal.SIGHUP)) -> None:
    """For scripts that create a segment without a supervisor: on these signals, unlink the owned
    segments, then do what the signal did before (call the previous handler, or terminate).

    Main thread only (Python's rule for signal handlers). The :class:`~nasrem.runtime.Supervisor`
    installs its own handlers instead (an orderly stop, then ``close()``).
    """
    for sig in signals:
        if sig in _previous_handlers:
            continue
        _previous_handlers[sig] = signal.signal(sig, _unlink_and_chain)


@dataclass(frozen=True)
class SegmentStatus:
    """One ``/dev/shm/nasrem_*`` file and what its header says.

    Attributes:
        name: segment name.
        path: file path.
        size: file size [bytes].
        alive: whether its creator process is alive (False for unreadable headers).
        header: decoded header, or None if truncated/garbage.
        reason: why it is an orphan (or ``"alive"``, ``"being created"``, ``"not accessible"``).
    """

    name: str
    path: str
    size: int
    alive: bool
    header: HeaderInfo | None
    reason: str

    @property
    def orphan(self) -> bool:
        """Whether the segment can be removed."""
        return self.reason.startswith("orphan")


def _status(path: str, grace_s: float) -> SegmentStatus:
    name = os.path.basename(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return SegmentStatus(name, path, 0, False, None, "gone")
    age_s = time.time() - st.st_mtime
    try:
        with open(path, "rb") as f:
            raw = f.read(HEADER_SIZE)
    except PermissionError:
        return SegmentStatus(name, path, st.st_size, True, None, "not accessible (another user)")
    except OSError as exc:
        return SegmentStatus(name, path, st.st_size, False, None, f"unreadable ({exc})")
    try:
        info = decode_header(name, raw)
    except GdsError as exc:
        if age_s < grace_s:
            return SegmentStatus(name, path, st.st_size, False, None, "being created")
        return SegmentStatus(name, path, st.st_size, False, None, f"orphan: {exc}")
    if process_alive(info.creator_pid, info.creator_start_ticks):
        return SegmentStatus(name, path, st.st_size, True, info, "alive")
    if process_alive(info.creator_pid):
        why = f"orphan: pid {info.creator_pid} now belongs to another process"
    else:
        why = f"orphan: creator pid {info.creator_pid} is gone"
    return SegmentStatus(name, path, st.st_size, False, info, why)


def list_segments(shm_dir: str = SHM_DIR, prefix: str = PREFIX, grace_s: float = 5.0) -> list[SegmentStatus]:
    """Every ``<shm_dir>/<prefix>*`` segment with its status, sorted by name."""
    try:
        names = sorted(n for n in os.listdir(shm_dir) if n.startswith(prefix))
    except FileNotFoundError:
        return []
    return [_status(os.path.join(shm_dir, n), grace_s) for n in names]


def find_orphans(shm_dir: str = SHM_DIR, prefix: str = PREFIX, grace_s: float = 5.0) -> list[SegmentStatus]:
    """Segments whose creator is dead (or whose header is garbage and older than ``grace_s`` [s])."""
    return [s for s in list_segments(shm_dir, prefix, grace_s) if s.orphan]


def clean_orphans(shm_dir: str = SHM_DIR, prefix: str = PREFIX, grace_s: float = 5.0) -> list[SegmentStatus]:
    """Remove the segments :func:`find_orphans` reports; returns those actually removed."""
    removed = []
    for s in find_orphans(shm_dir, prefix, grace_s):
        try:
            os.unlink(s.path)
        except FileNotFoundError:
            continue
        except OSError:
            continue
        removed.append(s)
    return removed
