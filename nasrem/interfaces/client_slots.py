"""Client slots of the Level-2 command interface: which process writes ``l2.client<k>``.

Records have one writer each, so every client process writes a slot of its own. A slot is claimed
with an open-file-description lock (Linux ``F_OFD_SETLK``) on byte ``k`` of the run's segment file
in ``/dev/shm``: taking it is atomic (two clients never get the same slot), the kernel releases it
when the process dies however it dies (SIGKILL included), and no file is left behind. The broker
(:mod:`nasrem.l2.command_node`) asks the kernel whether a slot is held (``F_OFD_GETLK``): a slot
whose lock is gone is a client that is gone, and its lease is freed.
"""

from __future__ import annotations

import fcntl
import os
import struct

from nasrem.interfaces.vocabulary import MAX_CLIENTS

# struct flock on Linux x86-64 and aarch64: l_type, l_whence (short), l_start, l_len (off_t), l_pid (int).
_FLOCK = "hhqqi4x"
_F_OFD_GETLK = getattr(fcntl, "F_OFD_GETLK", 36)
_F_OFD_SETLK = getattr(fcntl, "F_OFD_SETLK", 37)


def _flock(kind: int, slot: int) -> bytes:
    return struct.pack(_FLOCK, kind, os.SEEK_SET, slot, 1, 0)


class SlotsFull(Exception):
    """Every client slot of the run is held."""


class ClientSlot:
    """A held client slot: ``index`` is k of ``l2.client<k>``. Released by :meth:`release` or the
    process's exit."""

    def __init__(self, segment_path: str, index: int, fd: int) -> None:
        self.segment_path = segment_path
        self.index = index
        self._fd = fd

    @classmethod
    def claim(cls, segment_path: str) -> ClientSlot:
        """The first free slot of the run whose segment file is ``segment_path``; SlotsFull if none."""
        fd = os.open(segment_path, os.O_RDWR | os.O_CLOEXEC)
        for k in range(MAX_CLIENTS):
            try:
                fcntl.fcntl(fd, _F_OFD_SETLK, _flock(fcntl.F_WRLCK, k))
            except OSError:
                continue
            return cls(segment_path, k, fd)
        os.close(fd)
        raise SlotsFull(f"all {MAX_CLIENTS} client slots of the run are in use")

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # closing the open file description drops its lock
            self._fd = -1


class SlotWatch:
    """The broker's view of which slots are held (it holds none itself)."""

    def __init__(self, segment_path: str) -> None:
        self._fd = os.open(segment_path, os.O_RDONLY | os.O_CLOEXEC)

    def held(self, slot: int) -> bool:
        """Whether a live process holds slot ``slot``."""
        got = fcntl.fcntl(self._fd, _F_OFD_GETLK, _flock(fcntl.F_WRLCK, slot))
        return struct.unpack(_FLOCK, got)[0] != fcntl.F_UNLCK

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
