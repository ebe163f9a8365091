"""The global data system (NIST TN 1258 §4, fig. 5): typed records and ring buffers in shared memory.

It knows records, not robots or schedules. Start with :class:`GlobalDataSystem` and
:class:`~nasrem.gds.layout.Layout`; the memory-ordering assumptions are in :mod:`nasrem.gds.record`
and :mod:`nasrem.gds.futex`.
"""

from __future__ import annotations

from nasrem.gds.cleanup import clean_orphans, find_orphans, list_segments, unlink_on_signals
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.layout import Layout, RecordSpec, RingSpec
from nasrem.gds.record import AGE_NEVER_NS, ReadMeta, RecordReader, RecordWriter
from nasrem.gds.ring import RingReader, RingWriter
from nasrem.gds.status import Status

__all__ = [
    "AGE_NEVER_NS",
    "GlobalDataSystem",
    "Layout",
    "ReadMeta",
    "RecordReader",
    "RecordSpec",
    "RecordWriter",
    "RingReader",
    "RingSpec",
    "RingWriter",
    "Status",
    "clean_orphans",
    "find_orphans",
    "list_segments",
    "unlink_on_signals",
]
