"""The status code every record carries (NIST TN 1258 §2: "every request gets a status in return")."""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """Status of a published record value, set by its writer at each :meth:`RecordWriter.publish`.

    ``NO_DATA`` is what a reader reports for a record that has never been published.
    """

    OK = 0
    STALE = 1
    SINGULAR = 2
    DISABLED = 3
    ERROR = 4
    NO_DATA = 5

    @classmethod
    def name_of(cls, code: int) -> str:
        """The member name of ``code``, or ``"?<code>"`` for a value outside the enum (never raises)."""
        try:
            return cls(code).name
        except ValueError:
            return f"?{code}"
