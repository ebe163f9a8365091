"""When a node runs: period, phase, data that wakes it early, and its lockstep inputs.

The schedule is data, separate from what a node computes: the same node runs under the real-time
clock and the lockstep clock (:mod:`nasrem.runtime.clock`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from nasrem.errors import ConfigError


@dataclass(frozen=True)
class Input:
    """A record a node reads, and how many base ticks behind the reader it may be (lockstep).

    ``Input("hw.sample", 0)``: at tick k the reader needs the producer's value of tick k (the last tick
    <= k at which the producer was due). ``Input("td.command", 1)``: it needs the value of tick k-1
    (the arm computes tick k from the executor's command of tick k-1).

    ``holds_back``: the producer waits for this reader before it writes the next value (lockstep's
    back-pressure, so the reader sees the value of its tick). False: the reader only keeps pace with
    the producer and may see a newer value; the producer never waits for it (a gateway such as the
    Level-2 command interface, which must not hold the servo chain).
    """

    record: str
    lag_ticks: int = 0
    holds_back: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.record, str) or not self.record:
            raise ConfigError("schedule.inputs", f"input record {self.record!r} is not a record name")
        if isinstance(self.lag_ticks, bool) or not isinstance(self.lag_ticks, int) or self.lag_ticks < 0:
            raise ConfigError("schedule.inputs", f"lag of {self.record!r} must be an integer >= 0")


@dataclass(frozen=True)
class Schedule:
    """Period and phase of a node [ns], records whose new data wakes it early, lockstep inputs.

    Attributes:
        period_ns: cycle period [ns]; a multiple of the run's base period (the servo tick).
        phase_ns: offset of the node's grid from the run's epoch [ns], ``0 <= phase_ns < period_ns``.
            In real time it may fall between base ticks (e.g. half a servo period: a slow node then
            runs while the servo chain is idle); in lockstep the node runs at base ticks k with
            ``k ≡ phase_ns // base (mod period / base)``.
        wake_on: real time only: records that end the wait early once *all* of them have published
            since the previous cycle (at most one period before this cycle's window, never after its
            deadline: see :class:`nasrem.runtime.clock.RealTimeClock`).
        wake_on_any: real time only: records that end the wait early as soon as *one* of them has
            published since the previous cycle (a gateway woken by whichever client writes), within
            the same bounds; not together with ``wake_on``.
        inputs: lockstep only: the records the node reads, as :class:`Input` (or ``(record, lag)``
            pairs). Every record a node reads must be listed for lockstep runs to be deterministic.
    """

    period_ns: int
    phase_ns: int = 0
    wake_on: Sequence[str] = ()
    inputs: Sequence[Input] = ()
    wake_on_any: Sequence[str] = ()

    def __post_init__(self) -> None:
        for key in ("period_ns", "phase_ns"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"schedule.{key}", f"{v!r} is not an integer number of nanoseconds")
        if self.period_ns <= 0:
            raise ConfigError("schedule.period_ns", f"period {self.period_ns} ns must be > 0")
        if not 0 <= self.phase_ns < self.period_ns:
            raise ConfigError(
                "schedule.phase_ns", f"phase {self.phase_ns} ns must be in [0, period {self.period_ns} ns)"
            )
        for key in ("wake_on", "wake_on_any"):
            if isinstance(getattr(self, key), str):
                raise ConfigError(f"schedule.{key}", f"{key} is a list of record names, not a string")
            object.__setattr__(self, key, tuple(getattr(self, key)))
        if self.wake_on and self.wake_on_any:
            raise ConfigError(
                "schedule.wake_on_any", "a node wakes on all of wake_on or on any of wake_on_any, not both"
            )
        inputs = []
        item: object
        for item in self.inputs:
            if isinstance(item, Input):
                inputs.append(item)
            elif isinstance(item, tuple | list) and len(item) == 2:
                inputs.append(Input(item[0], item[1]))
            else:
                raise ConfigError("schedule.inputs", f"{item!r} is not Input(record, lag) or (record, lag)")
        object.__setattr__(self, "inputs", tuple(inputs))

    @classmethod
    def every(cls, period_s: float, phase_s: float = 0.0, **kwargs: object) -> Schedule:
        """A schedule from seconds: ``Schedule.every(1e-3)`` is 1 kHz."""
        return cls(round(period_s * 1e9), round(phase_s * 1e9), **kwargs)  # type: ignore[arg-type]

    @property
    def period_s(self) -> float:
        """Period [s]."""
        return self.period_ns * 1e-9
