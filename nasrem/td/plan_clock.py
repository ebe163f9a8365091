"""The plan's own time: it stops while the executor holds and ramps back to the run's rate on resume.

The planner (:mod:`nasrem.td.planner`) is a function of its time s [s]. Without holds s follows the
run's sample ticks, s = k·dt (dt the servo period), so a run without holds samples the plan exactly as
a plan anchored to the run's tick 0 would, bit for bit. While the executor holds the arm, s stands
still: the plan pauses where the arm was stopped instead of running on without it. On resume s does
not jump back to the run's rate: its rate ṡ rises from ``rate0`` (the fraction of the plan's speed the
arm still has, 0 after a long hold) to 1 over ``ramp_ticks`` with the quintic smoothstep β, so the set
point accelerates smoothly along the path; afterwards s runs at the run's rate again, delayed by the
hold plus half the ramp's missing speed.

The rate and its derivatives are what the chain rule needs to time-scale the plan's derivatives
(:meth:`PlanClock.scale`): ż_d = z'(s) ṡ, z̈_d = z''(s) ṡ² + z'(s) s̈, z⃛_d = z'''(s) ṡ³ + 3 z''(s) ṡ s̈ +
z'(s) s⃛.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np


class _Plan(Protocol):
    def peak_rates(self) -> tuple[np.ndarray, np.ndarray]: ...


def controlled_stop_ticks(plan: _Plan, period_s: float) -> int:
    """How long a controlled stop of ``plan`` takes [servo periods]: the plan's rate falls from 1 to 0
    with the smoothstep (:meth:`PlanClock.stop`), whose peak s̈ = 1.875 / T adds at most the plan's own
    peak acceleration to each component's (T = 1.875 max(v_peak / a_peak)); at least 50 ms."""
    v, a = plan.peak_rates()
    ratio = np.divide(v, a, out=np.zeros_like(v), where=a > 0)
    return max(round(0.05 / period_s), math.ceil(1.875 * float(ratio.max(initial=0.0)) / period_s))


def smoothstep(tau: float) -> tuple[float, float, float, float]:
    """The quintic smoothstep on τ in [0, 1] and what the clock needs of it.

    Returns (B(τ), β(τ), β'(τ), β''(τ)) with β = 10τ³ - 15τ⁴ + 6τ⁵ (0 → 1 with zero slope and curvature
    at both ends) and B = ∫₀^τ β (B(1) = 1/2); derivatives with respect to τ.
    """
    t2 = tau * tau
    t3 = t2 * tau
    u = 1.0 - tau
    big_b = t2 * t2 * (2.5 - 3.0 * tau + t2)
    beta = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
    d_beta = 30.0 * t2 * u * u
    dd_beta = 60.0 * tau * u * (1.0 - 2.0 * tau)
    return big_b, beta, d_beta, dd_beta


class PlanClock:
    """The plan time s [s] of each sample tick, with its rate ṡ [1], s̈ [1/s] and s⃛ [1/s²].

    ``dim``: the number of components of the plan's derivatives :meth:`scale` is given (the DOF for a
    joint plan, 6 for a twist).

    Call :meth:`pause` at every held cycle and :meth:`advance` at every running one (after
    :meth:`resume` when the previous cycle was held). ``s0``: the plan time at ``base_tick`` (a fresh
    run: 0 at tick 0); ``paused``: start paused at ``s0`` (a restarted executor, until its first
    running cycle resumes).
    """

    def __init__(self, period_s: float, dim: int, s0: float = 0.0, base_tick: int = 0, paused: bool = False) -> None:
        self.dt = period_s
        self.s = s0
        self.rate = 0.0 if paused else 1.0
        self.rate_d = 0.0
        self.rate_dd = 0.0
        self.paused = paused
        # Running: s = base_s + (tick - base_tick) dt.
        self._base_s = s0
        self._base_tick = base_tick
        # The resume ramp: from s = _ramp_s0 at tick _ramp_tick over _ramp_ticks ticks.
        self._ramp_tick = 0
        self._ramp_ticks = 0
        self._ramp_s0 = 0.0
        self._ramp_rate0 = 1.0
        # A controlled stop: ṡ from _stop_rate0 down to 0 over _stop_ticks from _stop_tick.
        self._stop_tick = 0
        self._stop_ticks = 0
        self._stop_s0 = 0.0
        self._stop_rate0 = 0.0
        self._stop_anchored = False
        # A commanded hold (brake): a stop that ends at rest with the law still running, until release.
        self._brake = False
        self.braked = False
        self._tmp = np.zeros(dim)  # the scaling's scratch, one value per component of the plan

    @property
    def resuming(self) -> bool:
        """True while the rate ramps back to 1 after a hold."""
        return self._ramp_ticks > 0

    @property
    def stopping(self) -> bool:
        """True while a controlled stop ramps the rate down (:meth:`stop`)."""
        return self._stop_ticks > 0

    @property
    def stopped(self) -> bool:
        """True once a controlled stop has brought the rate to 0 (the clock is then paused)."""
        return self._stop_ticks < 0

    def stop(self, tick: int, ramp_ticks: int) -> None:
        """A controlled stop from sample ``tick`` on: ṡ falls from its value at that sample to 0 over
        ``ramp_ticks`` (>= 1) with the smoothstep (peak |s̈| = 1.875 ṡ₀ / T), then the clock pauses for
        good. Paused or braked already: stopped at once."""
        if self.braked:
            self.braked = False
            self.pause()
        if self.paused:
            self._stop_ticks = -1
            return
        self._stop_tick = tick
        self._stop_ticks = max(1, ramp_ticks)
        self._stop_anchored = False

    def brake(self, tick: int, ramp_ticks: int) -> None:
        """A commanded hold (Level 2's HOLD or ABORT) from sample ``tick`` on: ṡ falls to 0 over
        ``ramp_ticks`` as in :meth:`stop`, but the clock then stands at rate 0 while the executor keeps
        running its law on the set point there (:attr:`braked`), until :meth:`release`. Paused
        already: braked at once (the resume after the pause keeps it braked)."""
        if self.braked or self.stopped:
            return
        if self.paused:
            self.braked = True
            return
        self._brake = True
        self.stop(tick, ramp_ticks)

    def release(self, tick: int, ramp_ticks: int) -> None:
        """End a commanded hold at sample ``tick``: ṡ rises from where it is back to 1 over ``ramp_ticks``."""
        if not (self.braked or self._brake) or self.stopped:
            return
        rate0 = self.rate
        self._brake = self.braked = False
        self._stop_ticks = 0
        if not self.paused:
            self._ramp_tick = tick
            self._ramp_ticks = max(1, ramp_ticks)
            self._ramp_s0 = self.s
            self._ramp_rate0 = rate0

    def pause(self) -> None:
        """The executor holds: s stays where the last running cycle left it, ṡ = 0 (a hold in the
        middle of a controlled stop ends it: stopped where it is; of a brake: braked where it is)."""
        self.paused = True
        self._ramp_ticks = 0
        if self._stop_ticks > 0 and self._brake:
            self._brake, self.braked = False, True
            self._stop_ticks = 0
        elif self._stop_ticks > 0:
            self._stop_ticks = -1
        self.rate = self.rate_d = self.rate_dd = 0.0

    def hold_at(self, s: float) -> None:
        """Pause at plan time ``s`` [s] (a restarted executor that could not read its last plan time)."""
        self.pause()
        self.s = s

    def resume(self, tick: int, ramp_ticks: int, rate0: float = 0.0) -> None:
        """Continue from the paused s at sample ``tick``; ṡ goes from ``rate0`` (in [0, 1]) to 1 over
        ``ramp_ticks`` (>= 1) ticks. Not after a controlled stop."""
        if self.stopped:
            raise RuntimeError("PlanClock.resume after a controlled stop")
        if not self.paused:
            raise RuntimeError("PlanClock.resume without a pause")
        if ramp_ticks < 1:
            raise ValueError(f"ramp_ticks must be >= 1, got {ramp_ticks}")
        self.paused = False
        if self.braked:  # a commanded hold outlasts the executor's own hold: stay at rate 0
            return
        self._ramp_tick = tick
        self._ramp_ticks = ramp_ticks
        self._ramp_s0 = self.s
        self._ramp_rate0 = min(max(rate0, 0.0), 1.0)

    def advance(self, tick: int) -> None:
        """s, ṡ, s̈, s⃛ for sample ``tick`` of a running cycle."""
        if self.paused:
            raise RuntimeError("PlanClock.advance while paused: resume first")
        if self.braked:
            self.rate = self.rate_d = self.rate_dd = 0.0
            return
        if self._stop_ticks > 0 and self._stop_anchored:
            self._advance_stopping(tick)
            return
        self._advance_running(tick)
        if self._stop_ticks > 0 and tick >= self._stop_tick:
            # The stop starts from where the clock is at this sample, at its rate there.
            self._stop_s0, self._stop_rate0 = self.s, self.rate
            self._stop_tick = tick
            self._stop_anchored = True
            self._advance_stopping(tick)

    def _advance_running(self, tick: int) -> None:
        n = self._ramp_ticks
        if n:
            k = tick - self._ramp_tick
            r0 = self._ramp_rate0
            T = n * self.dt
            if k < n:
                big_b, beta, d_beta, dd_beta = smoothstep(k / n)
                self.s = self._ramp_s0 + T * (r0 * (k / n) + (1.0 - r0) * big_b)
                self.rate = r0 + (1.0 - r0) * beta
                self.rate_d = (1.0 - r0) * d_beta / T
                self.rate_dd = (1.0 - r0) * dd_beta / (T * T)
                return
            # The ramp is over: back to the run's rate from where it ended (B(1) = 1/2).
            self._base_s = self._ramp_s0 + T * 0.5 * (1.0 + r0)
            self._base_tick = self._ramp_tick + n
            self._ramp_ticks = 0
        self.s = self._base_s + (tick - self._base_tick) * self.dt
        self.rate = 1.0
        self.rate_d = self.rate_dd = 0.0

    def _advance_stopping(self, tick: int) -> None:
        n, r0 = self._stop_ticks, self._stop_rate0
        k = tick - self._stop_tick
        T = n * self.dt
        if k >= n:  # at rest on the path: paused for good (braked: standing, the law running)
            self.s = self._stop_s0 + T * r0 * 0.5
            if self._brake:
                self._brake, self.braked = False, True
                self._stop_ticks = 0
                self.rate = self.rate_d = self.rate_dd = 0.0
                return
            self._stop_ticks = -1
            self.pause()
            return
        big_b, beta, d_beta, dd_beta = smoothstep(k / n)
        # ṡ = r0 (1 - β), s = s0 + T r0 (τ - B(τ))
        self.s = self._stop_s0 + T * r0 * (k / n - big_b)
        self.rate = r0 * (1.0 - beta)
        self.rate_d = -r0 * d_beta / T
        self.rate_dd = -r0 * dd_beta / (T * T)

    def scale(self, vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray) -> None:
        """Time-scale the plan's derivatives with respect to s (in place) into derivatives in time.

        Nothing to do at ṡ = 1, s̈ = s⃛ = 0 (so a run without holds is untouched); paused: all zero.
        """
        r, rd, rdd = self.rate, self.rate_d, self.rate_dd
        if r == 1.0 and rd == 0.0 and rdd == 0.0:
            return
        if r == 0.0 and rd == 0.0 and rdd == 0.0:
            vel[:] = acc[:] = jerk[:] = 0.0
            return
        tmp = self._tmp
        # z⃛ = z''' ṡ³ + 3 z'' ṡ s̈ + z' s⃛ (before z'' and z' are overwritten)
        jerk *= r * r * r
        np.multiply(acc, 3.0 * r * rd, out=tmp)
        jerk += tmp
        np.multiply(vel, rdd, out=tmp)
        jerk += tmp
        # z̈ = z'' ṡ² + z' s̈
        acc *= r * r
        np.multiply(vel, rd, out=tmp)
        acc += tmp
        vel *= r
