"""``nasrem inspect`` text: segment list and record snapshots, read-only."""

from __future__ import annotations

import io

import numpy as np

from nasrem.gds import GlobalDataSystem, Layout, RecordSpec, RingSpec, Status
from nasrem.gds.inspect import format_duration_ns, inspect_main, inspect_text

STATE = np.dtype([("q", "<f8", (3,)), ("sensor", "S8"), ("count", "<i4")])
LAYOUT = Layout(
    records=[RecordSpec("sp.joint_state", STATE, "sp", "θ [rad]"), RecordSpec("wm.never", STATE, "wm")],
    rings=[RingSpec("hw.samples", STATE, 8, "hw")],
)


def test_inspect_shows_records_rings_and_segments() -> None:
    with GlobalDataSystem.create(LAYOUT, process="sp") as gds:
        w = gds.writer("sp.joint_state")
        w.value["q"] = [0.1, -0.25, 3.0]
        w.value["sensor"] = b"enc"
        w.value["count"] = 7
        w.publish(cycle=42, status=Status.STALE)
        hw = GlobalDataSystem.attach(gds.name, LAYOUT, "hw")
        rw = hw.ring_writer("hw.samples")
        s = rw.new_sample()
        s["count"] = 5
        rw.append(s)
        text = inspect_text(gds.name)
        assert "sp.joint_state  [STALE]  writer sp  cycle 42" in text
        assert "q = [ 0.1  -0.25  3.  ]" in text
        assert "sensor = 'enc'" in text and "count = 7" in text
        assert "wm.never  [NO_DATA]" in text and "age never" in text
        assert "hw.samples  ring  writer hw  head 1  capacity 8" in text
        assert "alive" in text
        listing = inspect_text(None)
        assert gds.name in listing and "alive" in listing
        buf = io.StringIO()
        assert inspect_main(gds.name, once=True, out=buf) == 0
        assert "sp.joint_state" in buf.getvalue()
        hw.close()
    buf = io.StringIO()
    assert inspect_main("nasrem_no_such_run", once=True, out=buf) == 1
    assert "no segment" in buf.getvalue()


def test_format_duration() -> None:
    assert format_duration_ns(512) == "512 ns"
    assert format_duration_ns(1_500) == "1.5 µs"
    assert format_duration_ns(2_340_000) == "2.34 ms"
    assert format_duration_ns(3_000_000_000) == "3.00 s"
