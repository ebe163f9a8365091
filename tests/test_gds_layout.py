"""Layout: validation, offsets, hash stability, JSON round trip."""

from __future__ import annotations

import numpy as np
import pytest

from nasrem.errors import GdsError
from nasrem.gds.layout import ALIGN, CONTROL_SIZE, HEADER_SIZE, Layout, RecordSpec, RingSpec

JOINTS = np.dtype([("q", "<f8", (6,)), ("qd", "<f8", (6,)), ("valid", "?")])
PADDED = np.dtype({"names": ["a", "b"], "formats": ["<f8", ("<f4", (3,))], "offsets": [0, 16], "itemsize": 40})


def make_layout(version: int = 1, writer: str = "sp") -> Layout:
    return Layout(
        records=[
            RecordSpec("sp.joint_state", JOINTS, writer, "filtered θ, θ̇ [rad, rad/s]"),
            RecordSpec("wm.pad", PADDED, "wm"),
        ],
        rings=[RingSpec("hw.samples", JOINTS, 100, "hw")],
        version=version,
    )


def test_offsets_are_aligned_and_disjoint() -> None:
    lay = make_layout()
    areas = [lay.area(n) for n in lay.names]
    assert lay.data_offset >= HEADER_SIZE + len(lay.to_json())
    end = lay.data_offset
    for a in areas:
        assert a.offset % ALIGN == 0
        assert a.offset >= end
        end = a.offset + a.size
    assert lay.size == end
    ring = lay.area("hw.samples")
    assert ring.size >= CONTROL_SIZE + 100 * JOINTS.itemsize


def test_hash_is_stable_and_sensitive() -> None:
    a, b = make_layout(), make_layout()
    assert a.hash == b.hash
    assert make_layout(writer="other").hash != a.hash
    # docs and version do not change the hash (the version is checked on its own)
    assert (
        Layout(records=[RecordSpec("sp.joint_state", JOINTS, "sp", "different doc")]).hash
        == Layout(records=[RecordSpec("sp.joint_state", JOINTS, "sp")]).hash
    )
    assert make_layout(version=2).hash == a.hash
    bigger = Layout(records=a.records, rings=[RingSpec("hw.samples", JOINTS, 101, "hw")])
    assert bigger.hash != a.hash


def test_json_round_trip_keeps_dtypes_with_padding() -> None:
    lay = make_layout()
    back = Layout.from_json(lay.to_json())
    assert back.hash == lay.hash
    assert back.record("wm.pad").dtype == PADDED
    assert back.ring("hw.samples").capacity == 100


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"name": "bad name", "dtype": JOINTS, "writer": "sp"}, "dotted identifier"),
        ({"name": "sp.x", "dtype": np.float64, "writer": "sp"}, "structured"),
        ({"name": "sp.x", "dtype": np.dtype([("o", object)]), "writer": "sp"}, "Python objects"),
        ({"name": "sp.x", "dtype": JOINTS, "writer": ""}, "writer"),
    ],
)
def test_record_spec_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(GdsError, match=match):
        RecordSpec(**kwargs)


def test_duplicate_names_and_lookup_errors() -> None:
    with pytest.raises(GdsError, match="twice"):
        Layout(records=[RecordSpec("a.b", JOINTS, "x")], rings=[RingSpec("a.b", JOINTS, 4, "x")])
    with pytest.raises(GdsError, match="capacity"):
        RingSpec("a.r", JOINTS, 0, "x")
    lay = make_layout()
    with pytest.raises(GdsError, match=r"known: sp\.joint_state"):
        lay.area("nope")
    with pytest.raises(GdsError, match="ring buffer, not a record"):
        lay.record("hw.samples")


def test_with_records_adds_and_checks_conflicts() -> None:
    lay = make_layout()
    extra = RecordSpec("stats.sp", JOINTS, "sp")
    bigger = lay.with_records([extra, lay.record("sp.joint_state")])
    assert bigger.names[-2:] == ["stats.sp", "hw.samples"] or "stats.sp" in bigger.names
    with pytest.raises(GdsError, match="already declared differently"):
        lay.with_records([RecordSpec("sp.joint_state", JOINTS, "someone_else")])
