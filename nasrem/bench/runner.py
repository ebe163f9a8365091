"""``run_bench``: every section of a bench run, in order, into one summary."""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from typing import Any

from nasrem.bench.adaptation import bench_adaptation
from nasrem.bench.force import bench_force
from nasrem.bench.goals import SERVO_CHAIN, BenchPlan, evaluate_goals
from nasrem.bench.handoff import bench_gds
from nasrem.bench.kinematics import bench_inverses, bench_kinematics
from nasrem.bench.lockstep import bench_lockstep
from nasrem.bench.machine import _spread, interpreter_probe_ns, machine_description
from nasrem.bench.node_cycles import _step_node_set, bench_node_cycles
from nasrem.bench.realtime import bench_realtime
from nasrem.bench.viewer import bench_viewer


# -- the whole bench -------------------------------------------------------------------------------
def _one_process_ticks_per_s(cfg: dict[str, Any], ticks: int) -> float:
    """The run's nodes stepped in this process, back to back (:func:`bench_node_cycles`' stepping):
    ticks per second."""
    ticks = max(200, ticks // 2)
    _, wall_ns = _step_node_set(cfg, ticks, 300, paced=False)
    return round(ticks / (wall_ns / 1e9), 1)


def _bracketed_lockstep(cfg: dict[str, Any], plan: BenchPlan) -> dict[str, Any]:
    """``plan.lockstep_runs`` lockstep runs, each between two references taken just before and just
    after it (the interpreter probe and the same nodes stepped in one process; the host's speed moves):
    each run's rate is set against the means of its own two references, and the ratios are the
    medians over the runs."""
    probes, one_process, runs = [interpreter_probe_ns()], [_one_process_ticks_per_s(cfg, plan.node_ticks)], []
    for _ in range(plan.lockstep_runs):
        runs += bench_lockstep(cfg, plan.lockstep_s, 1)["runs"]
        probes.append(interpreter_probe_ns())
        one_process.append(_one_process_ticks_per_s(cfg, plan.node_ticks))
    rates = [r["cycles_per_s"] for r in runs]
    vs_inprocess = [rate / (0.5 * (a + b)) for rate, a, b in zip(rates, one_process, one_process[1:], strict=False)]
    x_probe = [rate * 0.5 * (a + b) for rate, a, b in zip(rates, probes, probes[1:], strict=False)]
    return {
        "duration_s": plan.lockstep_s,
        "runs": runs,
        "cycles_per_s": _spread(rates),
        "one_process_ticks_per_s": one_process,
        "interpreter_probe_ns": probes,
        "vs_inprocess": [round(x, 3) for x in vs_inprocess],
        "x_probe_ns": [round(x) for x in x_probe],
    }


def run_bench(
    cfg: dict[str, Any],
    plan: BenchPlan,
    extra_kinematics: list[dict[str, Any]] | None = None,
    with_cyclictest: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every measurement, in one run; returns the report (see the module docstring)."""
    say = log or (lambda m: None)
    t_start = time.monotonic()
    report: dict[str, Any] = {"machine": machine_description(), "config": cfg.get("source"), "plan": plan.__dict__}
    sections: dict[str, float] = {}

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        say(f"{name} ...")
        t0 = time.monotonic()
        out = fn()
        sections[name] = round(time.monotonic() - t0, 1)
        return out

    kin = timed(
        "kinematics",
        lambda: [bench_kinematics(c, plan.kin_rounds, plan.kin_inner) for c in [cfg, *(extra_kinematics or [])]],
    )
    report["kinematics"] = kin
    report["inverses"] = timed("inverses", lambda: bench_inverses(plan.kin_rounds, 4 * plan.kin_inner))
    report["node_cycles"] = timed("node_cycles", lambda: bench_node_cycles(cfg, plan.node_ticks))
    report["gds"] = timed("gds", lambda: bench_gds(plan.handoff_n, plan.repeats))
    report["lockstep"] = ls = timed("lockstep", lambda: _bracketed_lockstep(cfg, plan))
    probes = ls["interpreter_probe_ns"]
    report["machine"]["interpreter_probe_ns"] = {"before_lockstep": probes[0], "after_lockstep": probes[-1]}
    report["realtime"] = timed("realtime", lambda: bench_realtime(cfg, plan.realtime_s, plan.repeats, with_cyclictest))
    from nasrem.wm.bench import measure_world_model

    report["world_model"] = timed(
        "world_model", lambda: measure_world_model(rounds=plan.wm_rounds, inner=plan.wm_inner)
    )
    report["viewer"] = timed("viewer", lambda: bench_viewer(cfg, plan.viewer_s, plan.viewer_pairs))
    if plan.force_runs:
        report["force"] = timed("force", lambda: bench_force(plan.force_runs))
    report["adaptation"] = timed("adaptation", bench_adaptation)
    report["section_s"] = sections
    rt_ = report["realtime"]
    chain = {n: rt_["servo_compute_p50_us"][n]["median"] for n in SERVO_CHAIN}
    report["ratios"] = {
        "wm_kinematics_vs_pinocchio": kin[0]["ratio"],
        "gds_handoff_vs_pipe": round(report["gds"]["ratio"]["median"], 4),
        "gds_handoff_vs_python_futex": round(report["gds"]["ratio_vs_python_futex"]["median"], 3),
        "gds_spin_handoff_vs_pipe": report["gds"]["ratio_spinning_reader"],
        "wm_kinematics_vs_bare_lapack": kin[0]["ratio_vs_bare_lapack"],
        "wm_kinematics_vs_bare_compiled": kin[0]["ratio_vs_bare_compiled"],
        "lateness_p99_vs_cyclictest": round(rt_["ratio_lateness_p99"]["median"], 3),
        "block_triangular_vs_sr": report["inverses"]["ratio"],
    }
    if report["viewer"].get("measured"):
        report["ratios"]["viewer_on_vs_off_s2t_p99"] = report["viewer"]["on_vs_off_s2t_p99"]
        report["ratios"]["viewer_on_vs_off_miss_rate"] = report["viewer"]["on_vs_off_miss_rate"]
    report["lockstep_cycles_per_s"] = report["lockstep"]["cycles_per_s"]["median"]
    # The process split's cost: each multi-process lockstep run against the same nodes stepped in one
    # process around it; and each run's rate against the interpreter's speed (_bracketed_lockstep).
    report["ratios"]["lockstep_vs_inprocess"] = round(statistics.median(ls["vs_inprocess"]), 3)
    report["ratios"]["lockstep_cycles_x_probe_ns"] = round(statistics.median(ls["x_probe_ns"]))
    report["latency_us"] = {
        "sensor_to_torque_p50": rt_["sensor_to_torque_p50_us"]["median"],
        "sensor_to_torque_p99": rt_["sensor_to_torque_p99_us"]["median"],
    }
    report["servo_python_us_p50"] = {
        "realtime_per_node": chain,
        "realtime_max_node": max(chain.values()),
        "in_process_per_node": {n: report["node_cycles"]["nodes"][n]["p50_us"] for n in SERVO_CHAIN},
        "in_process_max_node": max(report["node_cycles"]["nodes"][n]["p50_us"] for n in SERVO_CHAIN),
        "in_process_paced_per_node": {n: report["node_cycles"]["paced_p50_us"][n] for n in SERVO_CHAIN},
    }
    report["goals"] = evaluate_goals(report)
    report["elapsed_s"] = round(time.monotonic() - t_start, 1)
    report["load_avg_1m_end"] = round(os.getloadavg()[0], 2)
    return report
