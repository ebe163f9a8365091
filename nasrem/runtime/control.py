"""The supervisor's own record: run state, the shared epoch, restarts per node.

Node processes read it to learn when to start (state RUNNING) and the epoch of the real-time grid
(all nodes share it, so phases line up across processes); tools read the restart counts.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum

import numpy as np

from nasrem.gds.layout import RecordSpec

SUPERVISOR = "supervisor"
SUPERVISOR_RECORD = "supervisor"


class RunState(IntEnum):
    """State of the run, in the supervisor record."""

    STARTING = 0
    RUNNING = 1
    STOPPING = 2
    STOPPED = 3


def supervisor_dtype(n_nodes: int) -> np.dtype:
    """The supervisor record's dtype for ``n_nodes`` nodes (per-node arrays in start order)."""
    n = max(1, n_nodes)
    return np.dtype(
        [
            ("state", "<i8"),
            ("pid", "<i8"),
            ("epoch_ns", "<i8"),
            ("base_period_ns", "<i8"),
            ("end_tick", "<i8"),
            ("heartbeat_ns", "<i8"),
            ("restarts_total", "<i8"),
            ("lockstep", "<i8"),
            ("n_nodes", "<i8"),
            ("restarts", "<i8", (n,)),
            ("pids", "<i8", (n,)),
        ]
    )


def supervisor_record_spec(node_names: Sequence[str]) -> RecordSpec:
    """The ``supervisor`` record for a run with ``node_names`` (writer: the supervisor)."""
    return RecordSpec(
        SUPERVISOR_RECORD,
        supervisor_dtype(len(node_names)),
        SUPERVISOR,
        doc="run state, epoch [ns, monotonic], base period [ns], end tick (-1: none), restarts and pids per node "
        "in start order: " + ", ".join(node_names),
    )
