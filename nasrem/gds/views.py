"""Reader conveniences for nodes: the newest value of a record, and named views of its fields.

Indexing a structured value by field name (``value["q"]``) builds a new view object each time (about a
microsecond); a cycle that touches twenty fields pays twenty of them. :class:`FieldViews` makes the
views once, in ``configure``: ``f = FieldViews(writer.value)``, then ``f.q[:] = q`` and
``f.tick[...] = k`` in the cycle write straight into the staging value (or read from a reader's copy).
"""

from __future__ import annotations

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
