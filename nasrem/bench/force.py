"""Force control on the table (``configs/puma_force.yaml``): the summary's force figures in lockstep and in
real time, side by side in one bench run.

The bounds are issue #16's: in lockstep settle <= 0.3 s, RMS <= 1 N at 20 N, overshoot <= 1.3, the slide's
position error RMS <= 2 mm; in real time within twice those on a quiet host. The real-time runs take the
start-up budget off (``servo.startup_budget: off``) so that a host over budget is measured rather than
refused; the chain's cost on this host is reported beside them (``nasrem.run.preflight``).
"""

from __future__ import annotations

from typing import Any

from nasrem.bench.machine import _spread

FORCE_CONFIG = "configs/puma_force.yaml"
FIGURES = ("settle_s", "rms_error_n", "overshoot_ratio", "motion_rms_error_m")
BOUNDS = {"settle_s": 0.3, "rms_error_n": 1.0, "overshoot_ratio": 1.3, "motion_rms_error_m": 0.002}


def _figures(summary: dict[str, Any]) -> dict[str, Any]:
    f = summary["force"] or {}
    return {
        "completed": f.get("completed"),
        **{k: f.get(k) for k in FIGURES},
        "sensor": f.get("sensor"),
        "executor_miss_rate": summary["nodes"]["executor"]["miss_rate"],
        "saturation_cycles": summary["safety"]["saturation_cycles"],
        "hold_cycles": summary["safety"]["hold_cycles"],
    }


def bench_force(runs: int) -> dict[str, Any]:
    """One lockstep run and ``runs`` real-time runs of the force task, with each run's figures."""
    from nasrem.config import load_config
    from nasrem.run import run
    from nasrem.run.preflight import measure_chain_cost
    from nasrem.run.runner import run_duration_s

    cfg = load_config(FORCE_CONFIG)
    duration = run_duration_s(cfg, None)
    lock = dict(cfg, clock="lockstep")
    lockstep = _figures(run(lock, duration, quiet=True))
    rt_cfg = load_config(FORCE_CONFIG, ["servo.startup_budget=off"])
    cost = measure_chain_cost(rt_cfg)
    realtime = [_figures(run(dict(rt_cfg, clock="realtime"), duration, quiet=True)) for _ in range(runs)]
    within = [all(r[k] is not None and r[k] <= 2 * BOUNDS[k] for k in FIGURES) for r in realtime]
    return {
        "config": FORCE_CONFIG,
        "bounds": BOUNDS,
        "lockstep": lockstep,
        "lockstep_within_bounds": all(lockstep[k] is not None and lockstep[k] <= BOUNDS[k] for k in FIGURES),
        "realtime": realtime,
        "realtime_within_twice_bounds": within,
        "realtime_median": {k: _spread([r[k] for r in realtime])["median"] for k in FIGURES},
        "chain_cost_us": {"p50": round(cost.p50_us, 1), "p95": round(cost.p95_us, 1), "per_node": cost.nodes_p50_us},
    }


def format_force(f: dict[str, Any]) -> list[str]:
    """The force section's lines of the bench report."""

    def row(name: str, r: dict[str, Any]) -> str:
        cells = "  ".join(f"{k} {r[k]:.4g}" if r[k] is not None else f"{k} -" for k in FIGURES)
        return f"  {name:<12}{cells}  (executor misses {100 * r['executor_miss_rate']:.2f} %)"

    lines = [f"force control ({f['config']}), against MuJoCo's contact force; bounds {f['bounds']}:"]
    lines.append(row("lockstep", f["lockstep"]))
    for i, r in enumerate(f["realtime"]):
        ok = "within 2x" if f["realtime_within_twice_bounds"][i] else "BEYOND 2x"
        lines.append(row(f"realtime {i + 1}", r) + f"  {ok}")
    c = f["chain_cost_us"]
    lines.append(
        f"  servo chain in one process on this host: p50 {c['p50']:.0f} us, p95 {c['p95']:.0f} us {c['per_node']}"
    )
    return lines
