"""Named views of a record value's fields, made once, so the servo cycle does no field look-ups.

Indexing a structured value by field name (``value["q"]``) builds a new view object each time (about a
microsecond); a cycle that touches twenty fields pays twenty of them. :class:`FieldViews` makes the
views once, in ``configure``: ``f = FieldViews(writer.value)``, then ``f.q[:] = q`` and
``f.tick[...] = k`` in the cycle write straight into the staging value (or read from a reader's copy).
"""

from __future__ import annotations

from typing import Any

import numpy as np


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
