"""Futex wake-ups the lockstep clock relies on: a wait for one cycle is woken by that cycle's publish
only, and a wait on several records returns on a publish of any of them."""

from __future__ import annotations

import ctypes
import errno
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from nasrem.errors import ConfigError
from nasrem.gds import GlobalDataSystem, Layout, RecordSpec, futex
from nasrem.gds.record import AnyPublish
from nasrem.runtime.clock import LockstepClock
from nasrem.runtime.lockstep import LockstepPlan
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input, Schedule
from nasrem.runtime.stats import CycleStats, stats_record_spec

MS = 1_000_000
LIVENESS_S = 60.0  # how long a test waits for a thread before it calls it broken (liveness only)
VALUE = np.dtype([("x", "<f8")])
needs_waitv = pytest.mark.skipif(not futex.FUTEX_WAITV_AVAILABLE, reason="futex_waitv needs Linux >= 5.16")


def _asleep(tid: int) -> bool:
    """Whether thread ``tid`` of this process is blocked (state S) in the kernel."""
    with open(f"/proc/self/task/{tid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] == "S"


def _wait_asleep(t: threading.Thread) -> None:
    deadline = time.monotonic() + LIVENESS_S
    while not (t.native_id is not None and _asleep(t.native_id)):
        assert time.monotonic() < deadline, "the waiting thread never blocked"
        time.sleep(0.001)


@pytest.mark.skipif(not futex.FUTEX_AVAILABLE, reason="no futexes")
def test_a_wait_for_one_cycle_is_woken_by_that_cycles_publish_only() -> None:
    word = ctypes.c_uint32(4)
    ts = futex.Timespec()
    out: list[int] = []
    t = threading.Thread(
        target=lambda: out.append(
            futex.wait_until(
                ctypes.addressof(word), 4, time.monotonic_ns() + int(LIVENESS_S * 1e9), ts, futex.cycle_bits(37)
            )
        )
    )
    t.start()
    _wait_asleep(t)
    # Publishes of other cycles wake nobody (the count the kernel returns), that of cycle 37 the waiter.
    assert [futex.wake_all(ctypes.addressof(word), futex.cycle_bits(c)) for c in (34, 35, 36)] == [0, 0, 0]
    assert futex.wake_all(ctypes.addressof(word), futex.cycle_bits(37)) == 1
    t.join(LIVENESS_S)
    assert out == [0]
    # Negative cycles (a producer's first publish before its first tick) wake every waiter.
    assert futex.cycle_bits(-1) == futex.FUTEX_BITSET_MATCH_ANY


@needs_waitv
def test_any_of_returns_on_either_word_and_times_out() -> None:
    a, b = ctypes.c_uint32(1), ctypes.c_uint32(2)
    waiter = futex.AnyOf([ctypes.addressof(a), ctypes.addressof(b)])
    # A word that no longer holds the expected value: at once.
    assert waiter.wait_until([1, 3], time.monotonic_ns() + int(LIVENESS_S * 1e9)) == 0
    # Nothing changes: the deadline.
    assert waiter.wait_until([1, 2], time.monotonic_ns() + 20 * MS) == errno.ETIMEDOUT
    out: list[int] = []
    t = threading.Thread(
        target=lambda: out.append(waiter.wait_until([1, 2], time.monotonic_ns() + int(LIVENESS_S * 1e9)))
    )
    t.start()
    _wait_asleep(t)
    b.value = 4
    assert futex.wake_all(ctypes.addressof(b)) == 1  # the second word's wake reaches the waiter
    t.join(LIVENESS_S)
    assert out == [0]
    with pytest.raises(ValueError, match="1 to 128"):
        futex.AnyOf([])


LAYOUT = Layout(records=[RecordSpec("up.x", VALUE, "up"), stats_record_spec("up"), stats_record_spec("me")])


@pytest.fixture
def gds() -> Iterator[GlobalDataSystem]:
    g = GlobalDataSystem.create(LAYOUT, process="up")
    try:
        yield g
    finally:
        g.close()


def test_a_released_input_gives_its_own_dependency() -> None:
    schedules = {"up": Schedule(MS), "me": Schedule(MS, inputs=[Input("up.x", 0)])}
    plain = LockstepPlan.build(LAYOUT, schedules, MS)
    early = LockstepPlan.build(LAYOUT, schedules, MS, {"up": ["up.x"]})
    assert [(d.node, d.offset, d.via) for d in plain.nodes["me"].deps] == [("up", 0, "")]
    assert [(d.node, d.offset, d.via) for d in early.nodes["me"].deps] == [("up", 0, "up.x")]
    # The producer still waits for the reader's completion (back-pressure is about the reader's read).
    assert [(d.node, d.offset, d.via) for d in early.nodes["up"].deps] == [("me", 1, "")]
    early.check()
    # A release on publish is of the node's own outputs.
    with pytest.raises(ConfigError, match="not among the outputs"):
        Ports(outputs=["up.y"], release_on_publish=["up.x"])


@needs_waitv
def test_a_reader_starts_on_the_released_record_or_else_on_the_completion(gds: GlobalDataSystem) -> None:
    plan = LockstepPlan.build(
        LAYOUT, {"up": Schedule(MS), "me": Schedule(MS, inputs=[Input("up.x", 0)])}, MS, {"up": ["up.x"]}
    )
    (dep,) = plan.nodes["me"].deps
    assert AnyPublish.available([gds.reader("stats.up"), gds.reader("up.x")])
    clock = LockstepClock(plan.nodes["me"], [(dep, gds.reader("stats.up"), gds.reader("up.x"))], MS, end_tick=2)
    stats = CycleStats(gds.writer("stats.up"))
    x = gds.writer("up.x")
    stats.publish(-1)
    clock.start()
    ticks: list[int] = []

    def consumer() -> None:
        while clock.wait():
            ticks.append(clock.tick)
            clock.finish(0)

    t = threading.Thread(target=consumer)
    t.start()
    _wait_asleep(t)
    x.publish(0)  # tick 0's record, the producer's cycle not complete: the reader runs tick 0
    deadline = time.monotonic() + LIVENESS_S
    while len(ticks) < 1 and time.monotonic() < deadline:
        time.sleep(0.001)
    assert ticks == [0]
    _wait_asleep(t)
    stats.publish(1)  # tick 1 completes without publishing the record: the reader runs tick 1
    t.join(LIVENESS_S)
    assert ticks == [0, 1]


@needs_waitv
def test_a_gateway_cycle_starts_on_any_one_of_its_records() -> None:
    from nasrem.runtime.clock import RealTimeClock

    layout = Layout(records=[RecordSpec(f"c{k}.msg", VALUE, f"c{k}") for k in range(3)])
    with GlobalDataSystem.create(layout, process="c1") as g:
        period = 10**10  # 10 s: the grid point is far; only a write can start the cycle soon
        clock = RealTimeClock(
            Schedule(period), period, time.monotonic_ns(), wake_on_any=[g.reader(f"c{k}.msg") for k in range(3)]
        )
        clock.start()
        woke: list[tuple[int, bool]] = []

        def gateway() -> None:
            assert clock.wait()
            woke.append((clock.tick, clock.early))

        t = threading.Thread(target=gateway)
        t.start()
        _wait_asleep(t)
        g.writer("c1.msg").publish(0)  # one client of three writes
        t.join(LIVENESS_S)
        assert woke == [(1, True)], "the cycle of the coming grid point ran early, on the write"
    with pytest.raises(ConfigError, match="not both"):
        Schedule(MS, wake_on=["a.x"], wake_on_any=["b.x"])


def test_a_writer_that_has_seen_a_waiter_wakes_every_later_wait(gds: GlobalDataSystem) -> None:
    """Once a publish finds a blocking reader counted, every later publish wakes without looking at
    the count again; a record nobody waits on is published without a wake call."""
    w = gds.writer("up.x")
    r = gds.reader("up.x")
    w.publish(0)
    assert not w._wakes  # no reader has blocked yet
    assert r.wait_newer(r.seq(), 0.0) == w.seq  # nothing newer: returns at once, and counts itself
    w.publish(1)
    assert w._wakes
    for cycle in (2, 3):
        seen: list[int] = []
        seq = r.seq()
        t = threading.Thread(target=lambda s=seq, out=seen: out.append(r.wait_newer(s, LIVENESS_S)))
        t.start()
        _wait_asleep(t)
        w.publish(cycle)
        t.join(LIVENESS_S)
        assert seen == [w.seq] and r.cycle() == cycle
