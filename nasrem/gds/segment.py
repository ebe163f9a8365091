"""The POSIX shared-memory segment of a run and its header.

One segment per run, named ``nasrem_<run_id>`` (``/dev/shm/nasrem_<run_id>`` on Linux), mode 0600.
It is the same kernel object ``multiprocessing.shared_memory.SharedMemory`` opens (``shm_open`` +
``mmap``, through CPython's own ``_posixshmem``), but opened here directly so that ownership is
explicit: on CPython 3.11 ``SharedMemory`` registers *every* opener with ``resource_tracker``, which
then unlinks the segment when an attaching process exits (CPython issue 116849; ``track=False``
arrived in 3.13), and registers the creator in a tracker process of its own that would race the
project's own orphan cleanup. Here only the creator unlinks (on close, at exit, from a signal
handler path), and segments left behind by a dead creator are found by their header
(:mod:`nasrem.gds.cleanup`).

Header (:data:`HEADER_DTYPE`, ``HEADER_SIZE`` bytes at offset 0; the magic is written last, so a
segment whose magic is missing is still being created or is garbage)::

    magic, header_version, layout_version, layout_hash (hex), run_id, creator_pid,
    creator_start_ticks (/proc/<pid>/stat field 22, detects pid reuse), created_unix_ns,
    created_mono_ns, total_size, layout_json_size, data_offset
"""

from __future__ import annotations

import _posixshmem
import contextlib
import mmap
import os
import secrets
import stat
import time
from dataclasses import dataclass

import numpy as np

from nasrem.errors import GdsError
from nasrem.gds.layout import HEADER_SIZE

#: Prefix of every segment name of the project.
PREFIX = "nasrem_"
#: Where Linux shows POSIX shared memory.
SHM_DIR = "/dev/shm"
MAGIC = b"NASRGDS1"
HEADER_VERSION = 1

HEADER_DTYPE = np.dtype(
    {
        "names": [
            "magic",
            "header_version",
            "layout_version",
            "layout_hash",
            "run_id",
            "creator_pid",
            "creator_start_ticks",
            "created_unix_ns",
            "created_mono_ns",
            "total_size",
            "layout_json_size",
            "data_offset",
        ],
        "formats": ["S8", "<u4", "<u4", "S64", "S64", "<i8", "<i8", "<i8", "<i8", "<u8", "<u8", "<u8"],
        "offsets": [0, 8, 12, 16, 80, 144, 152, 160, 168, 176, 184, 192],
        "itemsize": HEADER_SIZE,
    }
)


def new_run_id() -> str:
    """A run id unique on this machine: pid, creation time [s] and 32 random bits."""
    return f"{os.getpid()}_{int(time.time())}_{secrets.token_hex(4)}"


def segment_name(run_id: str) -> str:
    """The segment name of ``run_id`` (``nasrem_<run_id>``)."""
    return PREFIX + run_id


def normalize_name(name: str) -> str:
    """Accept ``nasrem_x``, ``/nasrem_x``, ``/dev/shm/nasrem_x`` or a bare run id ``x``."""
    name = os.path.basename(name.rstrip("/")) if "/" in name else name
    if not name.startswith(PREFIX):
        name = PREFIX + name
    return name


@dataclass(frozen=True)
class HeaderInfo:
    """The decoded segment header."""

    name: str
    header_version: int
    layout_version: int
    layout_hash: str
    run_id: str
    creator_pid: int
    creator_start_ticks: int
    created_unix_ns: int
    created_mono_ns: int
    total_size: int
    layout_json_size: int
    data_offset: int


def decode_header(name: str, raw: bytes | memoryview) -> HeaderInfo:
    """Decode a header; raises :class:`GdsError` naming the segment if it is short or not ours."""
    if len(raw) < HEADER_SIZE:
        raise GdsError(f"segment {name!r} is truncated ({len(raw)} bytes, header needs {HEADER_SIZE})")
    h = np.frombuffer(bytes(raw[:HEADER_SIZE]), dtype=HEADER_DTYPE, count=1)[0]
    if bytes(h["magic"]) != MAGIC:
        raise GdsError(f"segment {name!r} has no nasrem header (magic {bytes(h['magic'])!r}); not ready or garbage")
    try:
        return HeaderInfo(
            name=name,
            header_version=int(h["header_version"]),
            layout_version=int(h["layout_version"]),
            layout_hash=bytes(h["layout_hash"]).decode("ascii"),
            run_id=bytes(h["run_id"]).decode("ascii"),
            creator_pid=int(h["creator_pid"]),
            creator_start_ticks=int(h["creator_start_ticks"]),
            created_unix_ns=int(h["created_unix_ns"]),
            created_mono_ns=int(h["created_mono_ns"]),
            total_size=int(h["total_size"]),
            layout_json_size=int(h["layout_json_size"]),
            data_offset=int(h["data_offset"]),
        )
    except UnicodeDecodeError as exc:
        raise GdsError(f"segment {name!r} has a corrupt header ({exc})") from exc


def encode_header(info: HeaderInfo) -> bytes:
    """Encode a header (the magic included; the creator writes it last)."""
    h = np.zeros((), dtype=HEADER_DTYPE)
    h["magic"] = MAGIC
    h["header_version"] = info.header_version
    h["layout_version"] = info.layout_version
    h["layout_hash"] = info.layout_hash.encode("ascii")
    h["run_id"] = info.run_id.encode("ascii")
    h["creator_pid"] = info.creator_pid
    h["creator_start_ticks"] = info.creator_start_ticks
    h["created_unix_ns"] = info.created_unix_ns
    h["created_mono_ns"] = info.created_mono_ns
    h["total_size"] = info.total_size
    h["layout_json_size"] = info.layout_json_size
    h["data_offset"] = info.data_offset
    return h.tobytes()


class Segment:
    """A mapped POSIX shared-memory segment. Use :meth:`create` or :meth:`open`."""

    def __init__(self, name: str, mm: mmap.mmap, size: int, readonly: bool, owner: bool) -> None:
        self.name = name
        self.size = size
        self.readonly = readonly
        self.owner = owner
        self._mm: mmap.mmap | None = mm
        #: The whole mapping as bytes (read-only for read-only attaches).
        self.buf: memoryview = memoryview(mm)
        probe = np.frombuffer(mm, dtype=np.uint8, count=1)
        #: Address of the mapping in this process (for futex system calls).
        self.base_addr: int = probe.ctypes.data
        del probe
        self._unlinked = False

    @property
    def path(self) -> str:
        """``/dev/shm/<name>``."""
        return os.path.join(SHM_DIR, self.name)

    @classmethod
    def create(cls, name: str, size: int) -> Segment:
        """Create, size (zero-filled) and map a new segment with mode 0600 (fails if it exists)."""
        try:
            fd = _posixshmem.shm_open("/" + name, os.O_CREAT | os.O_EXCL | os.O_RDWR, mode=0o600)
        except FileExistsError:
            raise GdsError(f"segment {name!r} already exists") from None
        except OSError as exc:
            raise GdsError(f"cannot create segment {name!r}: {exc}") from exc
        try:
            os.fchmod(fd, 0o600)
            mode = stat.S_IMODE(os.fstat(fd).st_mode)
            if mode != 0o600:
                raise GdsError(f"segment {name!r} has mode {mode:o} after fchmod, expected 600")
            os.ftruncate(fd, size)
            mm = mmap.mmap(
                fd,
                size,
                flags=mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0),
                prot=mmap.PROT_READ | mmap.PROT_WRITE,
            )
        except BaseException:
            os.close(fd)
            with contextlib.suppress(OSError):
                _posixshmem.shm_unlink("/" + name)
            raise
        os.close(fd)
        return cls(name, mm, size, readonly=False, owner=True)

    @classmethod
    def open(cls, name: str, readonly: bool = False) -> Segment:
        """Map an existing segment (never registers it with ``resource_tracker``)."""
        try:
            fd = _posixshmem.shm_open("/" + name, os.O_RDONLY if readonly else os.O_RDWR, mode=0o600)
        except FileNotFoundError:
            raise GdsError(f"no segment {name!r} (is the run still alive? `nasrem inspect` lists them)") from None
        except PermissionError:
            raise GdsError(f"segment {name!r} belongs to another user (mode 0600)") from None
        except OSError as exc:
            raise GdsError(f"cannot open segment {name!r}: {exc}") from exc
        try:
            size = os.fstat(fd).st_size
            if size < HEADER_SIZE:
                raise GdsError(f"segment {name!r} is truncated ({size} bytes)")
            prot = mmap.PROT_READ if readonly else mmap.PROT_READ | mmap.PROT_WRITE
            mm = mmap.mmap(fd, size, flags=mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0), prot=prot)
        finally:
            os.close(fd)
        return cls(name, mm, size, readonly=readonly, owner=False)

    def unlink(self) -> None:
        """Remove the segment name (the creator only; existing mappings stay valid until closed)."""
        if self._unlinked:
            return
        self._unlinked = True
        with contextlib.suppress(FileNotFoundError):
            _posixshmem.shm_unlink("/" + self.name)

    def close(self) -> bool:
        """Unmap. Returns False if views are still exported (the mapping then goes with them)."""
        if self._mm is None:
            return True
        try:
            self.buf.release()
            self._mm.close()
        except BufferError:
            return False
        self._mm = None
        return True
