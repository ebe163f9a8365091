"""The servo level's latency supervisor (the overload issue): hold the arm when its chain is starved.

A starved machine makes the servo chain miss samples (no command computed from them, or one
published after the arm's next sampling instant, which the arm then never applies in time) and
compute commands from older states. Computed torque on a late or skipped state is a loop with more
delay than it was designed for; the drives' watchdog stops only a chain that sends nothing for
``plant.command_timeout_cycles``, and the executor's stale-input holds only a stale *support*. So the
executor watches its own chain, sample by sample (:class:`OverloadSupervisor`):

- the **miss rate** over a window of ``servo.overload.window_s``: samples that got no command, or one
  published more than :data:`LATE_PERIODS` periods after the sample (judged once a whole window has
  been seen: a run's, or a restarted executor's, first cycles are not a rate),
- **consecutive misses** (default: half the drives' watchdog, so the executor holds before they brake),
- the **age of the state** a command is computed from, against what the control law's stability
  margin allows (:func:`state_age_limit_s`: a quarter of its delay margin by default). A state older
  than that is never run through the law: that cycle holds (``HoldReason.STALE_STATE``).

Samples are counted by the arm's sample number (its plant clock), not its tick: a late arm process
skips tick numbers but no samples. Past any threshold it trips: the executor holds (gravity
compensation with damping, within the torque limits; ``HoldReason.OVERLOAD``, the causes in
``td.command.overload``), and the plan pauses. It resumes, through the resume blend, after
``servo.overload.settle_s`` in which the window's misses stayed at most half their limit and no run of
misses reached half of its limit. No process code and no allocation per sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nasrem.config.sections import GainsConfig, OverloadConfig
from nasrem.interfaces.vocabulary import OVERLOAD_CONSECUTIVE, OVERLOAD_MISS_RATE, OVERLOAD_STATE_AGE
from nasrem.wm.control import pd_delay_margin_s

#: A command published more than this many periods after its sample is a miss: it reached the arm two
#: sampling instants late or more. (One period late, a burst of the viewer's or another process's on the
#: same cores, adds a millisecond of delay, far inside the laws' margins: counted as a miss it tripped
#: holds in ordinary runs with 0.4 % executor misses.)
LATE_PERIODS = 2


def law_delay_margin_s(algorithm: str, gains: GainsConfig, inertia_diag: np.ndarray) -> float:
    """The delay margin [s] of the servo algorithm's feedback loop with these gains (see
    :func:`nasrem.wm.control.pd_delay_margin_s`): computed torque on its acceleration gains; the
    operational-space law on its Cartesian ones; the torque-gain laws (pd, pd_gravity, feedforward,
    and resolved rate's inner joint PD) on the joints' inertia ``inertia_diag`` [kg m²] (diag A(θ) at
    the start configuration, rotors included)."""
    if algorithm == "computed_torque":
        return pd_delay_margin_s(np.asarray(gains.kp), np.asarray(gains.kv))
    if algorithm in ("operational_space", "hybrid_force"):  # (hybrid_force: its position directions)
        return pd_delay_margin_s(np.asarray(gains.kp_cartesian), np.asarray(gains.kv_cartesian))
    assert gains.pd_kp is not None and gains.pd_kv is not None, "gains from nasrem.td.torque_gains.torque_gains"
    return pd_delay_margin_s(np.asarray(gains.pd_kp), np.asarray(gains.pd_kv), inertia_diag)


def state_age_limit_s(overload: OverloadConfig, delay_margin_s: float, period_s: float) -> float:
    """``servo.overload.max_state_age_s``, or by default a quarter of the law's delay margin; at
    least two servo periods (a command from the newest sample is one period old when it is applied)."""
    given = overload.max_state_age_s
    return max(2.0 * period_s, given if given is not None else 0.25 * delay_margin_s)


@dataclass(frozen=True)
class OverloadLimits:
    """The supervisor's thresholds, in samples and nanoseconds (from ``servo.overload``)."""

    period_ns: int
    window: int  # [samples]
    max_misses: int  # misses allowed in the window
    max_consecutive: int  # [samples]
    max_state_age_ns: int
    settle: int  # [samples]
    enabled: bool = True

    @classmethod
    def from_config(
        cls, o: OverloadConfig, command_timeout_cycles: int, period_s: float, delay_margin_s: float
    ) -> OverloadLimits:
        """The limits of ``servo.overload`` for servo period ``period_s`` [s] and the law's delay margin [s];
        the consecutive-miss limit defaults to half the drives' watchdog ``plant.command_timeout_cycles``."""
        window = max(1, round(o.window_s / period_s))
        consecutive = o.max_consecutive_misses
        if consecutive is None:
            consecutive = max(1, command_timeout_cycles // 2)
        return cls(
            period_ns=round(period_s * 1e9),
            window=window,
            max_misses=math.floor(o.max_miss_rate * window),
            max_consecutive=int(consecutive),
            max_state_age_ns=round(state_age_limit_s(o, delay_margin_s, period_s) * 1e9),
            settle=max(1, round(o.settle_s / period_s)),
            enabled=o.enabled,
        )


class OverloadSupervisor:
    """Sample-by-sample health of the servo chain (module docstring); :attr:`causes` is 0 while healthy,
    else the OVERLOAD_* bits of what was exceeded, held until the chain has been healthy for the
    settling time."""

    def __init__(self, limits: OverloadLimits) -> None:
        self.limits = limits
        self._missed = bytearray(limits.window)  # per sample slot (src % window): 1 = missed
        self.misses_in_window = 0
        self.run = 0  # consecutive missed samples up to the newest
        self.last_src = -1  # the last commanded sample number
        self.seen = 0
        self.healthy_for = 0
        self.causes = 0
        #: Trips so far, and the largest state age a command was computed from [ns].
        self.trips = 0
        self.max_state_age_ns = 0

    def _mark(self, sample: int, missed: int) -> None:
        slot = sample % self.limits.window
        self.misses_in_window += missed - self._missed[slot]
        self._missed[slot] = missed
        self.run = self.run + 1 if missed else 0
        if self.run > self.limits.max_consecutive:
            self._trip(OVERLOAD_CONSECUTIVE)

    def _trip(self, cause: int) -> None:
        if not self.limits.enabled:
            return
        if self.causes == 0:
            self.trips += 1
        self.causes |= cause
        self.healthy_for = 0

    def state_too_old(self, state_age_ns: int) -> bool:
        """Whether a state this old [ns] may not go through the control law (and trips the supervisor)."""
        if state_age_ns > self.max_state_age_ns:
            self.max_state_age_ns = state_age_ns
        if state_age_ns <= self.limits.max_state_age_ns or not self.limits.enabled:
            return False
        self._trip(OVERLOAD_STATE_AGE)
        return True

    def commanded(self, sample: int, latency_ns: int) -> int:
        """The arm's sample number ``sample`` (its plant clock in periods, which does not jump when the
        arm process is late) got a command published ``latency_ns`` after the sample; the samples since
        the last commanded one got none. Returns :attr:`causes`."""
        lim = self.limits
        skipped = sample - self.last_src - 1 if 0 <= self.last_src < sample else 0
        if skipped >= lim.window:  # a gap longer than the window: every slot missed
            self._missed[:] = b"\x01" * lim.window
            self.misses_in_window = lim.window
            self.run += skipped
            if self.run > lim.max_consecutive:
                self._trip(OVERLOAD_CONSECUTIVE)
        else:
            for j in range(sample - skipped, sample):
                self._mark(j, 1)
        late = 1 if latency_ns > LATE_PERIODS * lim.period_ns else 0
        self._mark(sample, late)
        self.last_src = sample
        self.seen += skipped + 1
        if self.seen >= lim.window and self.misses_in_window > lim.max_misses:
            self._trip(OVERLOAD_MISS_RATE)
        elif self.causes:
            # Settling: for the settling time, the window's misses at most half the limit and no run of
            # misses longer than half the consecutive limit (hysteresis: a chain hovering at a limit
            # does not toggle the hold; an isolated late command does not restart the settling).
            if 2 * self.run > lim.max_consecutive or 2 * self.misses_in_window > lim.max_misses:
                self.healthy_for = 0
            else:
                self.healthy_for += 1
                if self.healthy_for >= lim.settle:
                    self.causes = 0
        return self.causes
