"""Before a real-time run enables the arm: does its servo chain fit this host, are the cores its own?

``servo.startup_budget`` (on by default; real-time runs only, lockstep runs keep no deadlines):

- **the cores**: a real-time run on this project's 2-core machines takes both (the servo chain, the
  slow supports and the plant); a second one starves both chains. A later real-time run refuses to
  start while another real-time run is live, naming it (exit 2). Lockstep runs are never refused and
  never counted.
- **the timing budget**: the run's own nodes are stepped in this process on a scratch segment, paced
  at the servo period (:class:`~nasrem.inprocess.InProcessNodeSet`, wall-clock times), and the servo
  chain's compute per cycle is measured: the servo-rate nodes (the arm's plant step, SP, the
  kinematics support, the executor) summed per tick. Split over processes, the chain's sensor-to-
  torque latency came to 0.7-1.1x that median at p50 and 1.75-2.45x at p99 (this project's VM: at a
  median of 345 us the 34 s soak kept 0.47 % executor misses and a 606 us p99; at 195 us the quick
  bench had 475 us; ``nasrem bench`` reports the ratio each time), so the chain keeps its p99 within
  the period while its median in one process is within :data:`BUDGET_FRACTION` of it. (The median:
  the p95 of 300 paced cycles moved between 210 and 470 us from one quiet minute to the next, the
  median by 10 %; and the cost
  does not show busy loops on the other cores, which the sleeping chain pre-empts: the latency
  supervisor answers those.) Beyond that the run refuses to start (exit 2
  naming ``servo.rate_hz``, the measured cost and the highest rate that fits), or with
  ``servo.rate_hz: auto`` takes the highest of :data:`AUTO_RATES_HZ` that fits.

With ``servo.startup_budget: off`` neither check is made; the latency supervisor
(:mod:`nasrem.td.overload`) then holds the arm on its own when the chain is starved. The test suite
sets ``NASREM_STARTUP_BUDGET=off`` (its runs check behaviour, not this host's speed; the budget's own
tests clear it).
"""

from __future__ import annotations

import gc
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from nasrem.errors import ConfigError, GdsError
from nasrem.gds.cleanup import list_segments
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.segment import SHM_DIR
from nasrem.inprocess import InProcessNodeSet
from nasrem.runtime.control import SUPERVISOR_RECORD, RunState

#: The share of the servo period the chain's median compute in one process may take (see the docstring).
BUDGET_FRACTION = 0.4
#: The rates ``servo.rate_hz: auto`` chooses from, highest first [Hz].
AUTO_RATES_HZ = (1000.0, 500.0, 250.0, 200.0, 100.0)
#: Ticks stepped to measure, of which the first are warm-up (first calls, caches).
MEASURE_TICKS = 400
WARMUP_TICKS = 100
#: The environment variable that turns the checks off (the test suite's runs).
ENV_OFF = "NASREM_STARTUP_BUDGET"


@dataclass(frozen=True)
class ChainCost:
    """The servo chain's compute per cycle in one process [µs], and each node's median."""

    p50_us: float
    p95_us: float
    max_us: float
    nodes_p50_us: dict[str, float]


def measure_chain_cost(cfg: dict[str, Any], ticks: int = MEASURE_TICKS) -> ChainCost:
    """Step the run's nodes in this process, paced at the servo period, and time the servo-rate ones."""
    with InProcessNodeSet(cfg, "realtime") as ns:
        chain = [s.name for s, _, _ in ns.nodes if s.schedule.period_ns == ns.base_ns]
        period_ns = ns.base_ns
        gc.collect()
        gc.disable()  # as in a run's nodes, which freeze the collector before they start
        try:
            t_next = time.monotonic_ns()
            for k in range(ticks):
                ns.step(k, timed=True)
                t_next += period_ns
                wait_ns = t_next - time.monotonic_ns()
                if wait_ns > 0:
                    time.sleep(wait_ns * 1e-9)
                else:
                    t_next = time.monotonic_ns()  # late: pace from now, do not catch up
        finally:
            gc.enable()
        per_node = {n: np.asarray(ns.times[n][WARMUP_TICKS:], dtype=float) / 1e3 for n in chain}
    per_tick = np.sum(list(per_node.values()), axis=0)
    return ChainCost(
        float(np.percentile(per_tick, 50)),
        float(np.percentile(per_tick, 95)),
        float(per_tick.max()),
        {n: round(float(np.median(t)), 1) for n, t in per_node.items()},
    )


def _created_ns(path: str) -> int:
    try:
        return os.stat(path).st_ctime_ns
    except FileNotFoundError:
        return -1


def other_realtime_runs(own_segment: str | None = None, settle_s: float = 1.0) -> list[str]:
    """The live real-time runs on this machine (``run id (supervisor pid N)``); with ``own_segment``,
    only those whose segment was created before it (a younger one refuses on its own check). A
    segment still being created (its header not written yet) is waited for, up to ``settle_s``."""
    own_path = os.path.join(SHM_DIR, own_segment) if own_segment else None
    own_key = (_created_ns(own_path), own_segment) if own_path else None
    deadline = time.monotonic() + settle_s
    while True:
        found, pending = [], False
        for seg in list_segments():
            if seg.name == own_segment:
                continue
            if own_key is not None and (_created_ns(seg.path), seg.name) > own_key:
                continue
            if seg.header is None and seg.reason == "being created":
                pending = True
                continue
            if seg.alive and seg.header is not None and _is_realtime_run(seg.name):
                found.append(f"{seg.header.run_id} (supervisor pid {seg.header.creator_pid})")
        if found or not pending or time.monotonic() >= deadline:
            return found
        time.sleep(0.02)


def _is_realtime_run(segment: str) -> bool:
    """Whether the segment's supervisor says it is a real-time run that is starting or running."""
    try:
        gds = GlobalDataSystem.attach_any(segment)
    except GdsError:
        return False
    try:
        reader = gds.reader(SUPERVISOR_RECORD)
        value = reader.new_value()
        meta = reader.read(value)
        live = meta.seq > 0 and int(value["state"]) in (RunState.STARTING, RunState.RUNNING)
        return live and not int(value["lockstep"])
    except (GdsError, KeyError, ValueError):
        return False
    finally:
        gds.close()


def _budget_on(cfg: dict[str, Any]) -> bool:
    off = os.environ.get(ENV_OFF, "").lower() in ("off", "0", "false")
    return cfg["clock"] == "realtime" and bool(cfg["servo"]["startup_budget"]) and not off


def refuse_shared_cores(cfg: dict[str, Any], own_segment: str | None = None) -> None:
    """ConfigError (exit 2) when another real-time run is live (a real-time run with the budget on).

    Checked before the budget's measurement and again once this run's segment exists, before any of
    its nodes starts: of two runs started together, the one that created its segment second refuses.
    """
    if not _budget_on(cfg):
        return
    others = other_realtime_runs(own_segment)
    if others:
        raise ConfigError(
            "servo.startup_budget",
            f"another real-time run is live on this machine: {', '.join(others)}. Real-time runs share the "
            "cores and starve each other's servo chains. Stop it (nasrem stop RUN), run this one with "
            "--lockstep, or set servo.startup_budget: off (each run's latency supervisor then holds its arm "
            "whenever its chain is starved)",
        )


def startup_budget(cfg: dict[str, Any]) -> dict[str, Any]:
    """The start-up checks of a real-time run (module docstring). Returns what was found, for the
    summary; sets ``servo.rate_hz`` for ``auto``. Raises ConfigError (exit 2) when the run may not start."""
    if cfg["clock"] != "realtime":
        return {"checked": False, "why": "lockstep run"}
    if not _budget_on(cfg):
        return {"checked": False, "why": "servo.startup_budget: off"}
    refuse_shared_cores(cfg)
    cost = measure_chain_cost(cfg)
    fits_hz = BUDGET_FRACTION / (cost.p50_us * 1e-6)
    rate = float(cfg["servo"]["rate_hz"])
    found = {
        "checked": True,
        "chain_p50_us": round(cost.p50_us, 1),
        "chain_p95_us": round(cost.p95_us, 1),
        "chain_max_us": round(cost.max_us, 1),
        "nodes_p50_us": cost.nodes_p50_us,
        "fraction": BUDGET_FRACTION,
        "highest_rate_hz": round(fits_hz, 1),
    }
    what = (
        f"the servo chain ({', '.join(cost.nodes_p50_us)}) takes {cost.p50_us:.0f} us per cycle on this host "
        f"(median, p95 {cost.p95_us:.0f} us, measured in one process)"
    )
    if cfg.get("servo_rate_auto"):
        fitting = [r for r in AUTO_RATES_HZ if r <= fits_hz]
        if not fitting:
            raise ConfigError(
                "servo.rate_hz",
                f"auto: {what}; not even {AUTO_RATES_HZ[-1]:g} Hz fits (at most {fits_hz:.0f} Hz, "
                f"{BUDGET_FRACTION:.0%} of the period). servo.startup_budget: off starts anyway",
            )
        cfg["servo"]["rate_hz"] = fitting[0]
        found["rate_hz"] = fitting[0]
        found["auto"] = True
        return found
    if rate > fits_hz:
        nice = next((r for r in AUTO_RATES_HZ if r <= fits_hz), None)
        hint = f"set servo.rate_hz: {nice:g} (or auto)" if nice else "no rate of servo.rate_hz: auto fits either"
        raise ConfigError(
            "servo.rate_hz",
            f"{rate:g} Hz does not fit this host: {what}, more than {BUDGET_FRACTION:.0%} of the "
            f"{1e6 / rate:.0f} us period (split over processes its p99 latency is about 2x that). The highest rate "
            f"that fits is {fits_hz:.0f} Hz: {hint}; servo.startup_budget: off starts anyway (the latency "
            "supervisor then holds the arm when the chain is late)",
        )
    found["rate_hz"] = rate
    return found
