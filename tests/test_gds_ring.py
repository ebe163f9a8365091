"""Ring buffers: order, wrap-around, exact loss accounting for lapped readers, slot/commit."""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Iterator

import numpy as np
import pytest

from nasrem.errors import GdsError
from nasrem.gds import GlobalDataSystem, Layout, RingSpec

SAMPLE = np.dtype([("i", "<i8"), ("x", "<f8", (15,))])
CAP = 16
LAYOUT = Layout(rings=[RingSpec("hw.samples", SAMPLE, CAP, "hw"), RingSpec("hw.big", SAMPLE, 256, "hw")])


@pytest.fixture
def gds() -> Iterator[GlobalDataSystem]:
    with GlobalDataSystem.create(LAYOUT, process="hw") as g:
        yield g


def _append(w: object, n: int, start: int = 0) -> None:
    s = w.new_sample()  # type: ignore[attr-defined]
    for i in range(start, start + n):
        s["i"] = i
        s["x"] = i * 0.5
        w.append(s)  # type: ignore[attr-defined]


def test_reads_in_order_across_wrap(gds: GlobalDataSystem) -> None:
    w = gds.ring_writer("hw.samples")
    r = gds.ring_reader("hw.samples")
    buf = r.new_buffer(5)
    got: list[int] = []
    for block in range(10):  # 10 x 7 samples, the reader keeps up
        _append(w, 7, block * 7)
        while True:
            n, lost = r.read_new(buf)
            assert lost == 0
            if n == 0:
                break
            got.extend(buf["i"][:n].tolist())
            assert np.all(buf["x"][:n] == buf["i"][:n, None] * 0.5)
    assert got == list(range(70))
    assert r.lost_total == 0 and r.cursor == 70 == w.head()


def test_lapped_reader_reports_exactly_what_it_lost(gds: GlobalDataSystem) -> None:
    w = gds.ring_writer("hw.samples")
    r = gds.ring_reader("hw.samples")
    _append(w, 3)
    buf = r.new_buffer(CAP)
    assert r.read_new(buf) == (3, 0)
    _append(w, 100, 3)  # 100 more: only the last 16 survive
    n, lost = r.read_new(r.new_buffer(4))
    assert (n, lost) == (4, 100 - CAP)
    n2, lost2 = r.read_new(buf)
    assert (n2, lost2) == (CAP - 4, 0)
    assert buf["i"][: CAP - 4].tolist() == list(range(103 - CAP + 4, 103))
    assert r.lost_total == 100 - CAP
    assert r.read_new(buf) == (0, 0)


def test_start_oldest_and_latest(gds: GlobalDataSystem) -> None:
    w = gds.ring_writer("hw.samples")
    _append(w, 40)
    r = gds.ring_reader("hw.samples", start="oldest")
    buf = r.new_buffer(CAP)
    assert r.read_new(buf) == (CAP, 0)
    assert buf["i"][0] == 40 - CAP
    one = r.new_buffer(1)
    assert r.latest(one) == 39 and one["i"][0] == 39
    with pytest.raises(GdsError, match="start must be"):
        gds.ring_reader("hw.samples", start="yesterday")


def test_slot_commit(gds: GlobalDataSystem) -> None:
    w = gds.ring_writer("hw.samples")
    r = gds.ring_reader("hw.samples")
    slot = w.slot()
    slot["i"] = 123
    with pytest.raises(GdsError, match="twice"):
        w.slot()
    assert r.available() == 0, "not visible before commit"
    assert w.commit() == 1
    buf = r.new_buffer(2)
    assert r.read_new(buf) == (1, 0) and buf["i"][0] == 123
    with pytest.raises(GdsError, match="without slot"):
        w.commit()


def test_wait_new(gds: GlobalDataSystem) -> None:
    w = gds.ring_writer("hw.samples")
    r = gds.ring_reader("hw.samples")
    t0 = time.monotonic()
    assert r.wait_new(0.03) == 0
    assert time.monotonic() - t0 >= 0.025
    _append(w, 1)
    assert r.wait_new(1.0) == 1


def _fast_writer(name: str, n: int) -> None:
    g = GlobalDataSystem.attach(name, LAYOUT, "hw")
    w = g.ring_writer("hw.big")
    s = w.new_sample()
    for i in range(n):
        s["i"] = i
        s["x"] = float(i)
        w.append(s)
    g.close()


@pytest.mark.slow
def test_concurrent_lapping_never_returns_overwritten_samples(gds: GlobalDataSystem) -> None:
    """A writer process appends as fast as it can; a slow reader copies 200 samples at a time.

    Every returned sample must be intact (x == i) and in order, and read + lost must equal written.
    """
    total = 300_000
    ctx = multiprocessing.get_context("spawn")
    r = gds.ring_reader("hw.big")
    buf = r.new_buffer(200)
    p = ctx.Process(target=_fast_writer, args=(gds.name, total))
    p.start()
    read = 0
    lost = 0
    expected_next = 0
    torn = 0
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        n, k = r.read_new(buf)
        lost += k
        expected_next += k
        if n:
            idx = buf["i"][:n]
            torn += int(np.count_nonzero(buf["x"][:n] != idx[:, None]))
            assert idx[0] == expected_next and np.all(np.diff(idx) == 1)
            expected_next = int(idx[-1]) + 1
            read += n
        elif not p.is_alive() and r.available() == 0:
            break
        time.sleep(20e-6)
    p.join(10)
    assert p.exitcode == 0
    assert torn == 0
    assert read + lost == total, (read, lost)
    print(f"\nring lapping: read {read}, lost {lost} (counted), torn 0 of {total}")
