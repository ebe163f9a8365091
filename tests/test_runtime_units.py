"""Runtime pieces without processes: schedules, lockstep plans, clocks' accounting, stats, specs."""

from __future__ import annotations

import itertools
import math
import os
from pathlib import Path

import numpy as np
import pytest

from nasrem.errors import ConfigError
from nasrem.gds import GlobalDataSystem, Layout, RecordSpec
from nasrem.runtime import Input, LockstepPlan, NodeSpec, RestartPolicy, RtOptions, Schedule
from nasrem.runtime.clock import LockstepClock, RealTimeClock
from nasrem.runtime.lockstep import Dependency, last_due
from nasrem.runtime.rt import CpuLatencyRequest, RtReport, setup_process, sleep_until
from nasrem.runtime.stats import (
    HIST_BINS,
    HIST_EDGES_NS,
    CycleStats,
    histogram_bin,
    percentiles_from_histogram,
    stats_record_spec,
    summarize,
)
from nasrem.runtime.testing import chain_layout, chain_specs

MS = 1_000_000


def test_schedule_validation() -> None:
    s = Schedule(MS, 0, ["a.b"], [("a.b", 1)])
    assert s.wake_on == ("a.b",) and s.inputs == (Input("a.b", 1),)
    assert Schedule.every(1e-3).period_ns == MS
    with pytest.raises(ConfigError, match="phase"):
        Schedule(MS, MS)
    with pytest.raises(ConfigError, match="period"):
        Schedule(0)
    with pytest.raises(ConfigError, match="not a string"):
        Schedule(MS, wake_on="a.b")
    with pytest.raises(ConfigError, match="lag"):
        Input("a.b", -1)


def test_node_spec_validation() -> None:
    with pytest.raises(ConfigError, match="supervisor"):
        NodeSpec("supervisor", "m:f")
    with pytest.raises(ConfigError, match="module:callable"):
        NodeSpec("sp", "not a factory")
    with pytest.raises(ConfigError, match="cannot import"):
        NodeSpec("sp", "no_such_module_xyz:Node").resolve_factory()
    with pytest.raises(ConfigError, match="no attribute"):
        NodeSpec("sp", "nasrem.runtime.testing:Missing").resolve_factory()
    with pytest.raises(ConfigError, match="priority"):
        RtOptions(priority=120)
    policy = RestartPolicy(hang_periods=10, hang_min_s=0.5)
    assert policy.hang_timeout_ns(MS, lockstep=False) == 500 * MS
    assert policy.hang_timeout_ns(100 * MS, lockstep=False) == 1000 * MS
    assert policy.backoff_for(2) == pytest.approx(0.8)


def test_last_due_and_dependency() -> None:
    assert [last_due(4, 1, x) for x in range(-1, 10)] == [-1, -1, 1, 1, 1, 1, 5, 5, 5, 5, 9]
    d = Dependency("slow", 4, 1, 0, "")
    assert d.required(0) == -1 and d.required(6) == 5


def test_chain_plan_has_inputs_and_back_pressure() -> None:
    specs = chain_specs()
    plan = LockstepPlan.build(chain_layout(), {s.name: s.schedule for s in specs}, MS)
    plan.check()
    src = {d.node: d for d in plan.nodes["src"].deps}
    assert src["ctl"].offset == 1  # input with lag 1
    assert src["filt"].offset == 1  # back-pressure from a lag-0 reader: filt done with tick k-1
    ctl = {d.node: d for d in plan.nodes["ctl"].deps}
    assert ctl["src"].offset == 0  # back-pressure from src's lag-1 read: src done with tick k
    slow = plan.nodes["slow"]
    assert (slow.period, slow.phase) == (4, 1)
    assert [k for k in range(12) if slow.due(k)] == [1, 5, 9]
    assert slow.next_due(6) == 9


def test_deadlocking_plan_is_refused() -> None:
    vec = np.dtype([("x", "<f8")])
    lay = Layout(records=[RecordSpec("a.out", vec, "a"), RecordSpec("b.out", vec, "b")])
    scheds = {"a": Schedule(MS, inputs=[Input("b.out", 0)]), "b": Schedule(MS, inputs=[Input("a.out", 0)])}
    with pytest.raises(ConfigError, match="deadlocks: a at tick 0 waits for b"):
        LockstepPlan.build(lay, scheds, MS).check()
    with pytest.raises(ConfigError, match="multiple of the base period"):
        LockstepPlan.build(lay, {"a": Schedule(3 * MS // 2)}, MS)


def test_realtime_clock_counts_skipped_ticks_as_misses() -> None:
    clock = RealTimeClock(Schedule(MS, 200_000), MS, epoch_ns=0)
    clock._j = clock._window = 5
    assert clock.finish(5 * MS + 900_000) == 0 and clock._j == 6  # ended before deadline 6
    assert clock.deadline_ns(6) == 6 * MS + 200_000
    clock._window = 6
    assert clock.finish(8 * MS + 500_000) == 2 and clock._j == 9  # deadlines 7 and 8 skipped
    clock._window = 9
    assert clock.finish(9 * MS + 200_000) == 0 and clock._j == 10  # exactly on the deadline is on time
    # A cycle that caught up (tick 12 started in window 11, see RealTimeClock) is judged by its window.
    clock._j, clock._window = 12, 11
    assert clock.finish(12 * MS) == 0 and clock._j == 13
    clock._j, clock._window = 14, 13
    assert clock.finish(14 * MS + 500_000) == 1 and clock._j == 15  # deadline 14 passed: a miss


class SimulatedTime:
    """A simulated CLOCK_MONOTONIC for :class:`RealTimeClock`: sleeps and futex waits jump to their wake-up
    time, reading the clock costs 1 µs, a cycle's compute is added by the test. The clock's accounting
    is then checked exactly, whatever the host's speed or load (a real-time run can check none of it)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, now_ns: int) -> None:
        import types

        import nasrem.runtime.clock as clock_module

        self.now = now_ns
        monkeypatch.setattr(clock_module, "time", types.SimpleNamespace(monotonic_ns=self.monotonic_ns))
        monkeypatch.setattr(clock_module, "rt", types.SimpleNamespace(sleep_until=self.sleep_until))

    def monotonic_ns(self) -> int:
        self.now += 1_000
        return self.now

    def sleep_until(self, t_ns: int, spin_ns: int = 0) -> int:
        self.now = max(self.now, t_ns)
        return 0


class ScriptedUpstream:
    """A ``wake_on`` record (the reader's side) whose writer publishes sample k at ``publish_ns[k]``, with
    its publish time as the record's ``t_ns``."""

    def __init__(self, sim: SimulatedTime, publish_ns: list[int]) -> None:
        assert publish_ns == sorted(publish_ns)
        self.sim = sim
        self.publish_ns = publish_ns

    def count(self) -> int:
        """Samples published by now."""
        return sum(t <= self.sim.now for t in self.publish_ns)

    def seq(self) -> int:
        return 2 * self.count()

    def t_ns(self) -> int:
        n = self.count()
        return self.publish_ns[n - 1] if n else 0

    def wait_newer_until(self, seq: int, deadline_ns: int) -> int:
        """Block until a publish newer than ``seq`` or the deadline, as the futex wait does."""
        nxt = seq // 2  # the index of the first sample newer than seq
        if nxt < len(self.publish_ns) and self.publish_ns[nxt] <= deadline_ns:
            self.sim.now = max(self.sim.now, self.publish_ns[nxt])
        else:
            self.sim.now = max(self.sim.now, deadline_ns)
        return self.seq()


def _run_data_triggered_stage(
    monkeypatch: pytest.MonkeyPatch, period: int, publish_offsets_ns: list[int], compute_ns: int = 50_000
) -> list[tuple[int, int, int, bool, int]]:
    """A stage with ``wake_on`` its upstream, whose sample k is published ``publish_offsets_ns[k]`` after
    the epoch, on simulated time. Per cycle: (the newest sample k it read, or -1; the grid window it
    ran in; its misses; whether it was woken early by the data; its lateness [ns])."""
    epoch = 1_000_000_000_000
    sim = SimulatedTime(monkeypatch, epoch - 20 * MS)
    up = ScriptedUpstream(sim, [epoch + t for t in publish_offsets_ns])
    clock = RealTimeClock(Schedule(period), period, epoch_ns=epoch, wake_on=[up], spin_ns=0)  # type: ignore[list-item]
    clock.start()
    seen: list[tuple[int, int, int, bool, int]] = []
    while up.count() < len(publish_offsets_ns) or not seen or seen[-1][0] < len(publish_offsets_ns) - 1:
        assert clock.wait()
        k = up.count() - 1
        window = (sim.now - epoch) // period + 1  # the grid window it runs in
        sim.now += compute_ns
        misses = clock.finish(sim.now)
        seen.append((k, window, misses, clock.early, clock.lateness_ns))
        assert len(seen) < 100, seen
    return seen


def test_a_data_triggered_clock_starts_the_cycle_on_the_upstreams_publish(monkeypatch: pytest.MonkeyPatch) -> None:
    """A downstream stage of the chain (``wake_on`` its upstream) runs when the upstream publishes, 0.6 ms
    into each 2 ms window, not at its own deadline a period later: woken early, in the window of the
    sample, at the publish (within a few simulated clock reads), without a miss."""
    period = 2 * MS
    seen = _run_data_triggered_stage(monkeypatch, period, [k * period + 600_000 for k in range(8)])
    with_data = [s for s in seen if s[0] >= 0]
    assert [s[0] for s in with_data] == list(range(8)), seen  # every sample, once each
    assert all(early and window == k + 1 and misses == 0 for k, window, misses, early, _ in with_data), seen
    assert all(0 < lateness <= 10_000 for *_, lateness in with_data), seen
    # Before the first sample the stage waited out its deadline: not early, on time.
    assert all(not early and misses == 0 for k, _, misses, early, _ in seen if k < 0), seen


def test_a_data_triggered_clock_catches_up_after_late_data_instead_of_lagging_a_period(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The upstream publishes 0.6 ms into each 2 ms window; one sample comes late, 0.1 ms into the next
    window, just before the next sample. The stage must process every later sample on arrival (not a
    period later, at the next window's start), one tick ahead of its window, without a miss."""
    period = 2 * MS
    late = 4  # sample 4 is published 1.5 ms late, in the window of sample 5
    offsets = [k * period + (period + 100_000 if k == late else 600_000) for k in range(12)]
    seen = _run_data_triggered_stage(monkeypatch, period, offsets)
    # The window the late sample was due in timed out: a cycle on the old data, at its deadline.
    assert any(k == late - 1 and not early and m == 0 for k, _, m, early, _ in seen), seen
    after = [s for s in seen if s[0] > late and s[3]]
    assert [s[0] for s in after] == list(range(late + 1, 12))  # every later sample, once each
    # Sample k is published in window k + 1 and processed there (lagging: in window k + 2).
    assert [w for _, w, *_ in after] == [k + 1 for k, *_ in after], seen
    assert all(m == 0 for _, _, m, *_ in after), seen


def test_realtime_clock_sleeps_to_absolute_deadlines() -> None:
    import time

    start = time.monotonic_ns()
    clock = RealTimeClock(Schedule(2 * MS), MS, epoch_ns=start, spin_ns=20_000)
    clock.start()
    ticks = []
    for _ in range(5):
        assert clock.wait()
        assert time.monotonic_ns() >= clock.t_ns
        ticks.append(clock.tick)
        clock.finish(time.monotonic_ns())
    assert all(b - a >= 2 and (b - a) % 2 == 0 for a, b in itertools.pairwise(ticks))
    assert sleep_until(time.monotonic_ns() - 1) == 0


def test_lockstep_clock_waits_on_stats_cycles() -> None:
    """The clock runs tick k only once its dependency has completed tick k, and heartbeats while it waits.
    The producer publishes each tick only after a heartbeat since its last publish: whatever the threads'
    scheduling, every wait is a blocked one (a clock that did not heartbeat would stall the producer)."""
    import threading

    lay = Layout(records=[stats_record_spec("up"), stats_record_spec("me")])
    with GlobalDataSystem.create(lay, process="up") as gds:
        up = CycleStats(gds.writer("stats.up"))
        plan = LockstepPlan.build(
            Layout(records=[RecordSpec("up.x", np.dtype([("x", "<f8")]), "up")]),
            {"up": Schedule(MS), "me": Schedule(2 * MS, inputs=[Input("up.x", 0)])},
            MS,
        )
        deps = [(d, gds.reader(f"stats.{d.node}"), None) for d in plan.nodes["me"].deps if d.node == "up"]
        beat = threading.Event()
        beats = []

        def heartbeat() -> None:
            beats.append(1)
            beat.set()

        clock = LockstepClock(plan.nodes["me"], deps, MS, end_tick=5, heartbeat=heartbeat, heartbeat_interval_ns=5 * MS)
        clock.start()
        up.publish(-1)
        stalled = []

        def producer() -> None:
            for k in range(5):  # "me" runs ticks 0, 2, 4: the last needs up's tick 4
                if not beat.wait(60):  # liveness only: a clock that never heartbeats
                    stalled.append(k)
                beat.clear()
                up.publish(k)

        t = threading.Thread(target=producer)
        t.start()
        up_reader = gds.reader("stats.up")
        seen = []
        while clock.wait():
            seen.append((clock.tick, clock.t_ns, up_reader.cycle()))
            clock.finish(0)
        t.join()
        assert not stalled, f"no heartbeat while blocked before up's ticks {stalled}"
        assert [(k, t_ns) for k, t_ns, _ in seen] == [(0, 0), (2, 2 * MS), (4, 4 * MS)]
        assert all(up_cycle >= k for k, _, up_cycle in seen), seen  # never ahead of its input
        assert len(beats) >= 5


class _CompletionCounter:
    """A stand-in for a producer's stats reader: each wait on it is logged and completes the tick."""

    def __init__(self, name: str, log: list[str], done: int = -1) -> None:
        self.name, self.log, self.done = name, log, done

    def cycle(self) -> int:
        return self.done

    def wait_cycle_until(self, cycle: int, deadline_ns: int, exact: bool = False) -> int:
        self.log.append(self.name)
        self.done = cycle
        return cycle


def test_lockstep_clock_waits_first_for_the_dependency_met_last() -> None:
    """The dependency the clock blocked on last at a tick is the first it waits for at the next, so a
    node whose inputs arrive in a fixed order sleeps once per tick; the ticks run are unchanged."""
    plan = LockstepPlan.build(
        Layout(
            records=[RecordSpec("a.x", np.dtype([("x", "<f8")]), "a"), RecordSpec("b.x", np.dtype([("x", "<f8")]), "b")]
        ),
        {"a": Schedule(MS), "b": Schedule(MS), "me": Schedule(MS, inputs=[Input("a.x", 0), Input("b.x", 0)])},
        MS,
    )
    log: list[str] = []
    readers = {"a": _CompletionCounter("a", log, done=0), "b": _CompletionCounter("b", log)}
    deps = [(d, readers[d.node], None) for d in plan.nodes["me"].deps]
    assert [d.node for d, _, _ in deps] == ["a", "b"]  # the plan's order
    clock = LockstepClock(plan.nodes["me"], deps, MS, end_tick=3)  # type: ignore[arg-type]
    clock.start()
    assert clock.wait() and clock.tick == 0
    assert log == ["b"]  # a had completed tick 0 already
    clock.finish(0)
    assert clock.wait() and clock.tick == 1
    assert log == ["b", "b", "a"]  # b first now; a, met last, leads at tick 2
    clock.finish(0)
    assert clock.wait() and clock.tick == 2
    assert log == ["b", "b", "a", "a", "b"]
    assert readers["a"].done == readers["b"].done == 2


def test_lockstep_clock_that_never_blocks_still_stops() -> None:
    """Blocking waits look at the stop flag; a node whose dependencies are always met looks every
    ``_STOP_CHECK_EVERY`` ticks, so it stops within that many."""
    from nasrem.runtime import clock as clock_module

    plan = LockstepPlan.build(
        Layout(records=[RecordSpec("a.x", np.dtype([("x", "<f8")]), "a")]),
        {"a": Schedule(MS), "me": Schedule(MS, inputs=[Input("a.x", 0)])},
        MS,
    )
    ahead = _CompletionCounter("a", [], done=10**9)
    stop = [False]
    deps = [(d, ahead, None) for d in plan.nodes["me"].deps]
    clock = LockstepClock(plan.nodes["me"], deps, MS, stop=lambda: stop[0])  # type: ignore[arg-type]
    clock.start()
    for _ in range(100):
        assert clock.wait()
        clock.finish(0)
    stop[0] = True
    ran = 0
    while clock.wait():
        clock.finish(0)
        ran += 1
    assert ran < clock_module._STOP_CHECK_EVERY
    assert ahead.log == []  # it never blocked


def test_histogram_bins_and_percentiles() -> None:
    assert histogram_bin(0) == 0 and histogram_bin(999) == 0
    assert histogram_bin(10**9) == HIST_BINS - 1
    assert len(HIST_EDGES_NS) == HIST_BINS + 1
    rng = np.random.default_rng(0)
    samples = np.exp(rng.uniform(np.log(2e3), np.log(5e6), 20000)).astype(np.int64)
    counts = np.zeros(HIST_BINS, dtype=np.int64)
    for s in samples:
        counts[histogram_bin(int(s))] += 1
    est = percentiles_from_histogram(counts, (50, 99, 99.9), max_ns=float(samples.max()))
    ratio = (HIST_EDGES_NS[1] / HIST_EDGES_NS[0]) * 1.01
    for q in (50, 99, 99.9):
        truth = float(np.percentile(samples, q))
        assert truth / ratio <= est[q] <= truth * ratio, (q, est[q], truth)
    assert all(math.isnan(v) for v in percentiles_from_histogram(np.zeros(HIST_BINS)).values())


def test_cycle_stats_counters_and_summary() -> None:
    lay = Layout(records=[stats_record_spec("n")])
    with GlobalDataSystem.create(lay, process="n") as gds:
        st = CycleStats(gds.writer("stats.n"))
        st.record_cycle(5_000, 20_000, 0, False)
        st.record_cycle(-3, 30_000, 2, True)  # early wake-up clipped to 0 lateness, 2 misses
        st.record_cycle(1_000, 10_000, 1, False)
        st.record_cycle(1_000, 10_000, 0, False)
        st.set_error("boom")
        st.publish(7, now_ns=123)
        r = gds.reader("stats.n")
        v = r.new_value()
        assert r.read(v).cycle == 7
        s = summarize(v)
        assert s["cycles"] == 4 and s["misses"] == 3 and s["max_consecutive_misses"] == 3
        assert s["consecutive_misses"] == 0 and s["early_wakeups"] == 1
        assert s["compute_max_us"] == 30.0 and s["lateness_max_us"] == 5.0
        assert s["heartbeat_ns"] == 123 and s["last_tick"] == 7 and s["error"] == "boom"
        assert 9.0 <= s["compute_p50_us"] <= 25.0


def test_setup_process_reports_instead_of_failing() -> None:
    rep = setup_process(RtOptions(cpus=(999,), pdeathsig=0), RtReport())  # 0: leave pytest alone
    assert rep.timer_slack_ns == 1 and rep.pdeathsig
    assert any("affinity" in p for p in rep.problems)
    assert "slack 1 ns" in rep.summary()


def _system_cpu_latency_us() -> int:
    with open(CpuLatencyRequest.PATH, "rb") as f:
        return int.from_bytes(f.read(4), "little", signed=True)


@pytest.mark.skipif(
    not os.access(CpuLatencyRequest.PATH, os.W_OK), reason="needs write access to /dev/cpu_dma_latency (root)"
)
def test_cpu_latency_request_is_in_force_while_held() -> None:
    with CpuLatencyRequest(3) as req:
        assert req.held and req.problem is None
        assert _system_cpu_latency_us() <= 3  # the kernel's value: the lowest request of all processes
    assert not req.held


def test_cpu_latency_request_reports_instead_of_failing(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(CpuLatencyRequest, "PATH", str(tmp_path / "no-such-device"))
    with CpuLatencyRequest(0) as req:
        assert not req.held and req.problem is not None and "no-such-device" in req.problem
    with CpuLatencyRequest(None) as none:
        assert not none.held and none.problem is None
