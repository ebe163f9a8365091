"""Reader conveniences for nodes: the newest value of a record, and named views of its fields.

Indexing a structured value by field name (``value["q"]``) builds a new view object each time (about a
microsecond); a cycle that touches twenty fields pays twenty of them. :class:`FieldViews` makes the
views once, in ``configure``: ``f = FieldViews(writer.value)``, then ``f.q[:] = q`` and
``f.tick[...] = k`` in the cycle write straight into the staging value (or read from a reader's copy).
:class:`FieldCopies` goes one step further for the copies a cycle makes every time between the same
arrays (a node's state into its record and its history sample): each pair as a byte copy.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from nasrem.gds.record import ReadMeta, RecordReader


class FieldViews:
    """Attribute access to views of every field of a structured value (shape ``()``)."""

    def __init__(self, value: np.ndarray) -> None:
        if value.dtype.names is None:
            raise TypeError(f"expected a structured value, got dtype {value.dtype}")
        self._value = value
        for name in value.dtype.names:
            setattr(self, name, value[name])

    def __getattr__(self, name: str) -> Any:  # only called for unknown names
        fields = ", ".join(self._value.dtype.names or ())
        raise AttributeError(f"record has no field {name!r}; fields are {fields}")


class LatestValue:
    """A record reader with its own value buffer and metadata; ``poll()`` is True when it changed."""

    def __init__(self, reader: RecordReader, skip_current: bool = False) -> None:
        """``skip_current``: what the record holds now is not new (a taker of commands started late)."""
        self.reader = reader
        self.value = reader.new_value()
        self.meta = ReadMeta()
        s = reader.seq() if skip_current else 0
        self._seen = s - (s & 1)

    def rewind(self) -> None:
        """The next poll reads the current value again, as new."""
        self._seen = -1

    def poll(self) -> bool:
        """Read when the sequence moved; True when a new consistent value was copied."""
        if self.reader.seq() == self._seen:
            return False
        meta = self.reader.read(self.value, self.meta)
        if meta.seq == 0 or not meta.consistent:
            return False
        self._seen = meta.seq
        return True

    @property
    def published(self) -> bool:
        return self._seen > 0


def _byte_view(a: np.ndarray, what: str) -> memoryview:
    if not a.flags.c_contiguous:
        raise ValueError(f"{what}: a byte copy needs a contiguous array")
    return a.reshape(-1).view(np.uint8).data


# Pairs of dtypes whose values have the same bytes: numpy's bool is one byte, 0 or 1.
_SAME_BYTES = {(np.dtype(bool), np.dtype(np.uint8)), (np.dtype(np.uint8), np.dtype(bool))}


class FieldCopies:
    """``dst[...] = src`` for fixed pairs of arrays, as byte copies: :meth:`copy` once per cycle.

    numpy's ``dst[:] = src`` costs 0.4-0.7 µs for a 6-vector (about 1 µs from bool into a uint8 field: a
    cast), a memoryview byte copy about a third of that. The pairs must have the same shape and dtype
    (or bool and uint8) and be contiguous. The copies hold the arrays themselves: an owner that rebinds
    a source (makes a new array) builds its copies again.
    """

    def __init__(self, pairs: Iterable[tuple[np.ndarray, np.ndarray]]) -> None:
        self._pairs: list[tuple[memoryview, memoryview]] = []
        for i, (dst, src) in enumerate(pairs):
            if dst.shape != src.shape or (dst.dtype != src.dtype and (dst.dtype, src.dtype) not in _SAME_BYTES):
                raise ValueError(f"pair {i}: {src.dtype} {src.shape} into {dst.dtype} {dst.shape}: not the same bytes")
            if not dst.flags.writeable:
                raise ValueError(f"pair {i}: the destination is read-only")
            self._pairs.append((_byte_view(dst, f"pair {i} destination"), _byte_view(src, f"pair {i} source")))

    def copy(self) -> None:
        """Every pair's source into its destination."""
        for dst, src in self._pairs:
            dst[:] = src
