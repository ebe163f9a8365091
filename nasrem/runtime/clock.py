"""The two clocks a node runs under, with the same node code: real time and lockstep.

Both have the same small interface, used by the runner's loop::

    clock.start()
    while clock.wait():                 # blocks until the next tick is due; False = stop
        node.cycle(clock.tick, clock.t_ns)
        misses = clock.finish(end_ns)   # deadline misses (skipped ticks) of this cycle

``tick`` is always counted in *base* ticks (the servo tick of the run) from the run's epoch, so a
dynamics node with a 10 ms period at a 1 ms base sees ticks 0, 10, 20... under both clocks. ``t_ns``
is the tick's scheduled time: the absolute CLOCK_MONOTONIC deadline in real time, ``tick * base``
(from 0) in lockstep, so node code that only uses differences and ages behaves the same.
"""

from __future__ import annotations

import errno
import time
from collections.abc import Callable, Sequence

from nasrem.gds.record import AnyPublish, RecordReader
from nasrem.runtime import rt
from nasrem.runtime.lockstep import Dependency, NodePlan
from nasrem.runtime.schedule import Schedule


class RealTimeClock:
    """Absolute deadlines on a fixed grid ``epoch + phase + j * period`` (no drift, no catch-up bursts).

    Each wait sleeps with an absolute ``clock_nanosleep`` until ``spin_ns`` before the deadline and
    busy-waits the rest. With ``wake_on`` readers it instead blocks on their futexes (timeout: the
    same deadline) and starts the cycle as soon as *all* of them have published since the previous
    cycle, at most one period before the cycle's own window ``[D - period, D]`` opens. A cycle that
    ends after the deadline following its window's makes the clock skip to the first grid point still
    ahead; every skipped tick is a deadline miss.

    Why one period early: the data usually arrives a fixed time into the window (the upstream's
    deadline plus its compute). When it is late once, past the window's end, the cycle that window
    owed times out and the late data is processed in the next window; the following sample then
    arrives while that window's cycle is already done. Holding it to the next window's start (as a
    "never before the previous deadline" rule does) delays every later sample by nearly a period, and
    the chain stays in that phase until another disturbance: measured here as a second mode of the
    sensor-to-torque latency at ~1.1 ms in ~14 % of the samples. Catching up instead runs the
    cycle on arrival; its tick is then one grid point ahead of its window, and its misses are counted
    from the window it ran in (:meth:`finish`), so they are judged as strictly as an on-time cycle's.

    With ``wake_on_any`` readers the cycle starts as soon as *one* of them has published since the
    previous cycle (one ``futex_waitv`` on all of them), within the same bounds: a gateway such as
    the Level-2 command interface answers a client's write at once instead of at its next grid point.
    Without ``futex_waitv`` it keeps to its grid.

    Lateness is wake time - deadline, or, for an early (data-triggered) wake-up, wake time - the
    newest ``t_ns`` among the ``wake_on`` records (the upstream's scheduled tick time if it publishes
    with its cycle's ``t_ns``, else its write time), or among the ``wake_on_any`` records that woke it.
    """

    kind = "realtime"

    def __init__(
        self,
        schedule: Schedule,
        base_period_ns: int,
        epoch_ns: int,
        wake_on: Sequence[RecordReader] = (),
        spin_ns: int = 50_000,
        stop: Callable[[], bool] = lambda: False,
        wake_on_any: Sequence[RecordReader] = (),
    ) -> None:
        self.period_ns = schedule.period_ns
        self.phase_ns = schedule.phase_ns
        self.base_period_ns = base_period_ns
        self.epoch_ns = epoch_ns
        self._wake_on = list(wake_on)
        self._last_seq = [0] * len(self._wake_on)
        any_of = list(wake_on_any)
        self._any = AnyPublish(any_of) if any_of and AnyPublish.available(any_of) else None
        self._any_readers = any_of if self._any is not None else []
        self._any_last = [0] * len(self._any_readers)
        self._spin_ns = spin_ns
        self._stop = stop
        self._j = 0
        self._window = 0  # grid index of the window the current cycle started in (j, or j-1 if early)
        #: Base tick of the current cycle.
        self.tick = -1
        #: Scheduled time of the current cycle (its deadline) [ns, monotonic].
        self.t_ns = 0
        #: Lateness of the current wake-up [ns].
        self.lateness_ns = 0
        #: Whether the current cycle was started early by upstream data.
        self.early = False

    def now_ns(self) -> int:
        """CLOCK_MONOTONIC now [ns]."""
        return time.monotonic_ns()

    def deadline_ns(self, j: int) -> int:
        """Deadline of grid point ``j`` [ns]."""
        return self.epoch_ns + self.phase_ns + j * self.period_ns

    def start(self) -> None:
        """Begin at the first grid point not in the past."""
        now = time.monotonic_ns()
        self._j = max(0, -(-(now - self.epoch_ns - self.phase_ns) // self.period_ns))
        self._window = self._j
        for i, r in enumerate(self._wake_on):
            s = r.seq()
            self._last_seq[i] = s - (s & 1)
        for i, r in enumerate(self._any_readers):
            s = r.seq()
            self._any_last[i] = s - (s & 1)

    def _sleep_until(self, t_ns: int, spin_ns: int) -> bool:
        while True:
            r = rt.sleep_until(t_ns, spin_ns)
            if r == 0:
                return True
            if r == errno.EINTR and self._stop():
                return False

    def wait(self) -> bool:
        """Block until the next cycle is due; False if a stop was requested meanwhile."""
        D = self.deadline_ns(self._j)
        early = False
        if self._wake_on:
            # At most one window early (catching up, see the class docstring); never further ahead.
            if self._j > 1 and not self._sleep_until(D - 2 * self.period_ns, 0):
                return False
            early = True
            for i, r in enumerate(self._wake_on):
                last = self._last_seq[i]
                s = r.wait_newer_until(last, D - self._spin_ns)
                while s <= last and time.monotonic_ns() < D:
                    if self._stop():
                        return False
                    if time.monotonic_ns() < D - self._spin_ns:
                        s = r.wait_newer_until(last, D - self._spin_ns)
                    else:
                        s = r.seq()
                        s -= s & 1
                if s <= last:
                    early = False
                    break
            now = time.monotonic_ns()
            if early:
                trigger = 0
                for r in self._wake_on:
                    t = r.t_ns()
                    if t > trigger:
                        trigger = t
                self.lateness_ns = now - trigger
            else:
                self.lateness_ns = now - D
            for i, r in enumerate(self._wake_on):
                s = r.seq()
                self._last_seq[i] = s - (s & 1)
            self._window = self._j - 1 if early and now < D - self.period_ns else self._j
        elif self._any is not None:
            if self._j > 1 and not self._sleep_until(D - 2 * self.period_ns, 0):
                return False
            woken = self._wait_any(D)
            if woken is None:
                return False
            now = time.monotonic_ns()
            early = woken >= 0
            self.lateness_ns = now - (woken if early else D)
            self._window = self._j - 1 if early and now < D - self.period_ns else self._j
        else:
            self._window = self._j
            if not self._sleep_until(D, self._spin_ns):
                return False
            self.lateness_ns = time.monotonic_ns() - D
        if self._stop():
            return False
        self.early = early
        self.tick = (self._j * self.period_ns + self.phase_ns) // self.base_period_ns
        self.t_ns = D
        return True

    def _wait_any(self, deadline_ns: int) -> int | None:
        """Block until one ``wake_on_any`` record has published since the last cycle or the deadline:
        the newest ``t_ns`` among those that did (-1: none did, the deadline came), None on stop."""
        group, last = self._any, self._any_last
        assert group is not None
        while True:
            seqs = group.snapshot()
            trigger = -1
            for i, s in enumerate(seqs):
                if s - (s & 1) > last[i]:
                    t = self._any_readers[i].t_ns()
                    trigger = max(trigger, t, 0)
            if trigger >= 0 or time.monotonic_ns() >= deadline_ns:
                for i, s in enumerate(seqs):
                    last[i] = s - (s & 1)
                return trigger
            if self._stop():
                return None
            group.wait_until(seqs, deadline_ns)

    def finish(self, end_ns: int) -> int:
        """Close the cycle that ended at ``end_ns``; returns the number of deadlines missed: the grid
        points after the one following the cycle's window that passed before it ended."""
        w = self._window
        if end_ns <= self.deadline_ns(w + 1):
            self._j += 1
            return 0
        m = -(-(end_ns - self.epoch_ns - self.phase_ns) // self.period_ns)
        misses = m - (w + 1)
        self._j = max(self._j + 1, m)
        return misses

    def slack_ns(self, now_ns: int) -> int:
        """Time left until the next deadline [ns]."""
        return self.deadline_ns(self._j) - now_ns


#: A lockstep node that never blocks checks for a stop every this many ticks.
_STOP_CHECK_EVERY = 64


class LockstepClock:
    """The simulated arm's tick drives every node: wait for the dependencies of tick k, then run it.

    ``deps`` pairs each :class:`Dependency` of the node's :class:`NodePlan` with a reader of the
    ``stats.<node>`` record of the node it depends on, and for a dependency ``via`` a record its
    producer releases on publish, a reader of that record too (None: wait for the completion only,
    also where ``futex_waitv`` is missing). Such a dependency is met when the record carries the tick
    required or the producer completed it, whichever comes first: one wait on both records
    (:class:`~nasrem.gds.record.AnyPublish`). While blocked, the clock calls ``heartbeat``
    every ``heartbeat_interval_ns`` so the supervisor can tell waiting from hanging. ``lateness_ns``
    here is the time spent waiting for the dependencies. No deadlines, no misses.

    The dependencies are waited for one after the other, and the one that was met last at a tick is
    waited for first at the next: the others are then usually met by the time it is, so the node
    sleeps once per tick. In the plan's order the executor would block on the arm's completion
    first, be woken by it (a wake-up in the arm's cycle, which SP on the same CPU waits behind), and
    block again on SP's sample. Only the order of the waits changes: every dependency is met before
    the tick runs, so the run's values are the same.
    """

    kind = "lockstep"

    def __init__(
        self,
        plan: NodePlan,
        deps: Sequence[tuple[Dependency, RecordReader, RecordReader | None]],
        base_period_ns: int,
        start_tick: int = 0,
        end_tick: int | None = None,
        stop: Callable[[], bool] = lambda: False,
        heartbeat: Callable[[], None] = lambda: None,
        heartbeat_interval_ns: int = 100_000_000,
    ) -> None:
        self.plan = plan
        self.period_ns = plan.period * base_period_ns
        self.base_period_ns = base_period_ns
        # Per dependency: the producer's stats reader, and for an early release the record's reader
        # with the wait on both (None: the completion only).
        self._deps: list[tuple[Dependency, RecordReader, tuple[RecordReader, AnyPublish] | None]] = []
        for dep, done, via in deps:
            # Early release where the producer runs no faster than this node: a wait on two records
            # is woken by each of their publishes, and a slow node would wake at every servo tick
            # for nothing; it waits for the completion alone, woken by that tick's publish only.
            early = None
            if via is not None and dep.period >= plan.period and AnyPublish.available([done, via]):
                early = (via, AnyPublish([done, via]))
            self._deps.append((dep, done, early))
        self._start_tick = start_tick
        #: First tick not to run (exclusive); None = run until stopped.
        self.end_tick = end_tick
        self._stop = stop
        self._heartbeat = heartbeat
        self._hb_ns = heartbeat_interval_ns
        self._k = 0
        self.tick = -1
        self.t_ns = 0
        self.lateness_ns = 0
        self.early = False
        self._unblocked = 0  # waits in a row that found every dependency met

    def now_ns(self) -> int:
        """Simulated time of the current tick [ns] (``tick * base period``)."""
        return self.t_ns

    def start(self) -> None:
        """Begin at the first due tick at or after ``start_tick``."""
        self._k = self.plan.next_due(self._start_tick)

    def wait(self) -> bool:
        """Block until every dependency of the next due tick is complete; False at the end or on stop."""
        k = self._k
        if self.end_tick is not None and k >= self.end_tick:
            return False
        t0 = time.monotonic_ns()
        last_hb = t0
        deps = self._deps
        last_blocked = -1
        # The fast path, each dependency met already, is inline: the producer's last due tick at or
        # before k - offset (Dependency.required) against its completed tick (or the released record's).
        for i, (dep, r, early) in enumerate(deps):
            x = k - dep.offset
            if x < dep.phase:
                continue
            need = x - (x - dep.phase) % dep.period
            if r.cycle() >= need or (early is not None and early[0].cycle() >= need):
                continue
            last_hb = self._block(need, r, early, last_hb)
            if last_hb < 0:
                return False
            last_blocked = i
        if last_blocked >= 0:
            if self._stop():
                return False
            if last_blocked > 0:  # the dependency met last this tick is waited for first at the next one
                deps.insert(0, deps.pop(last_blocked))
        else:  # a node that finds everything ready still answers a stop (only blocking waits look)
            self._unblocked += 1
            if self._unblocked >= _STOP_CHECK_EVERY:
                self._unblocked = 0
                if self._stop():
                    return False
        self.lateness_ns = time.monotonic_ns() - t0
        self.tick = k
        self.t_ns = k * self.base_period_ns
        return True

    def _block(self, need: int, r: RecordReader, early: tuple[RecordReader, AnyPublish] | None, last_hb: int) -> int:
        """Wait until the producer behind ``r`` has completed tick ``need`` (or, with ``early``, the
        released record carries it), heartbeating every interval after ``last_hb`` [ns, monotonic];
        returns the last heartbeat's time, -1 on stop."""
        while r.cycle() < need:
            if early is not None:
                seqs = early[1].snapshot()
                if early[0].cycle() >= need or r.cycle() >= need:
                    break
            if self._stop():
                return -1
            now = time.monotonic_ns()
            if now - last_hb >= self._hb_ns:
                self._heartbeat()
                last_hb = now
            if early is not None:
                early[1].wait_until(seqs, last_hb + self._hb_ns)
            else:
                r.wait_cycle_until(need, last_hb + self._hb_ns, exact=True)
        return last_hb

    def finish(self, end_ns: int) -> int:
        """Close the cycle; lockstep has no deadlines, so no misses."""
        self._k += self.plan.period
        return 0

    def slack_ns(self, now_ns: int) -> int:
        """Lockstep has no deadlines: always 0."""
        return 0
