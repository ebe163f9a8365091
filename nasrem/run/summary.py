"""The run summary (the JSON of ``--summary``) and the table printed at the end of a run."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from nasrem.errors import ConfigError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.interfaces.vocabulary import REQUEST_ORIGINS
from nasrem.run.goals import EXIT_DIVERGED, judge_goals
from nasrem.run.monitor import RunMonitor
from nasrem.runtime.stats import stats_record_name, summarize
from nasrem.runtime.supervisor import Supervisor


def _node_summary(gds: GlobalDataSystem, name: str) -> dict[str, Any]:
    r = gds.reader(stats_record_name(name))
    v = r.new_value()
    r.read(v)
    s = summarize(v)
    cycles = int(s["cycles"])
    misses = int(s["misses"])
    return {
        "cycles": cycles,
        "misses": misses,
        "miss_rate": round(misses / max(cycles + misses, 1), 6),
        "max_consecutive_misses": int(s["max_consecutive_misses"]),
        "lateness_us": {k: round(float(s[f"lateness_{k}_us"]), 1) for k in ("p50", "p99", "p999", "max")},
        "compute_us": {k: round(float(s[f"compute_{k}_us"]), 1) for k in ("p50", "p99", "max")},
        "restarts": int(s.get("restarts", 0)),
        "state": s["state_name"],
    }


def _round(x: float | None, digits: int = 6) -> float | None:
    return None if x is None or math.isnan(x) else float(f"{x:.{digits}g}")


def _sp_rejections(gds: GlobalDataSystem) -> int:
    """How many joint readings SP's comparators rejected in the run (its running total)."""
    r = gds.reader("sp.joint_state")
    v = r.new_value()
    r.read(v)
    return int(v["rejections_total"])


def _sp_requests(gds: GlobalDataSystem) -> dict[str, int]:
    """How many requests World Modeling sent SP in the run (§2.1), by why: the config, a ``nasrem set``,
    TD's feedback (``sp.retune``)."""
    r = gds.reader("wm.sp_request")
    v = r.new_value()
    r.read(v)
    return {name: int(v["sent"][origin]) for origin, name in REQUEST_ORIGINS.items()}


def _payload_summary(gds: GlobalDataSystem, cfg: dict[str, Any]) -> dict[str, Any] | None:
    """The dynamics support's payload estimate at the end of the run next to the plant's payload (tool frame)."""
    p = cfg["wm"]["payload"]
    if not p["estimate"]:
        return None
    r = gds.reader("wm.dynamics")
    v = r.new_value()
    r.read(v)
    mass, com = float(v["payload_mass_kg"]), np.array(v["payload_com_m"], dtype=float)
    plant_mass, plant_com = cfg["plant"]["payload_mass_kg"], np.array(cfg["plant"]["payload_com_m"], dtype=float)
    return {
        "estimated_mass_kg": round(mass, 4),
        "estimated_com_m": [round(float(x), 4) for x in com],
        "plant_mass_kg": plant_mass,
        "plant_com_m": cfg["plant"]["payload_com_m"],
        "mass_error_kg": round(mass - plant_mass, 4),
        "com_error_m": round(float(np.linalg.norm(com - plant_com)), 4),
        "filter_hz": p["filter_hz"],
        "forgetting": p["forgetting"],
        # wm.payload.adapt: the mass the dynamics terms carried at the end (None: adaptation off)
        "in_model_kg": round(float(v["payload_in_model_kg"]), 4) if p["adapt"] else None,
    }


def check_output_folder(option: str, path: str | None) -> None:
    """ConfigError (exit 2, before anything runs) when the folder ``path`` would be written into is
    missing: a run's figures must not be lost at its end."""
    if path is not None and not Path(path).resolve().parent.is_dir():
        raise ConfigError(option, f"no such folder: {Path(path).resolve().parent}")


def report_summary(summary: dict[str, Any], path: str | None, what: str = "nasrem: run") -> int:
    """The end of a command that ran the node set: the summary written to ``path`` (when given) and the
    reason when the run failed (``what failed: ...`` on stderr); returns the run's exit code."""
    if path:
        Path(path).write_text(json.dumps(summary, indent=2) + "\n")
        print(f"summary written to {path}")
    if summary["exit_code"]:
        print(f"{what} failed: {summary['stop_reason']}", file=sys.stderr)
    return int(summary["exit_code"])


def build_summary(
    cfg: dict[str, Any], mon: RunMonitor, sup: Supervisor, wall_s: float, exit_code: int
) -> dict[str, Any]:
    nodes = {n: _node_summary(sup.gds, n) for n in sup.node_names}
    servo_cycles = mon.servo_samples
    summary: dict[str, Any] = {
        "config": cfg.get("source"),
        "overrides": list(cfg.get("overrides", [])),
        "robot": mon.robot.name,
        "robot_source": cfg["robot"],
        "mode": cfg["clock"],
        "servo_algorithm": cfg["td"]["servo_algorithm"],
        "servo_rate_hz": cfg["servo"]["rate_hz"],
        "dynamics_period_s": cfg["wm"]["dynamics"]["period_s"],
        "servo_cycles": servo_cycles,
        "arm_samples": mon.hw_samples,
        "duration_s": round(mon.hw_samples / cfg["servo"]["rate_hz"], 4),
        "wall_s": round(wall_s, 3),
        "tracking": {
            "rms_joint_error_rad": _round(mon.joint_err.rms()),
            "max_joint_error_rad": _round(mon.joint_err.max) if mon.joint_err.count else None,
            "tail_rms_joint_error_rad": _round(mon.joint_err.tail_rms()),
            "rms_cartesian_error_m": _round(mon.cart_err.rms()),
            "max_cartesian_error_m": _round(mon.cart_err.max) if mon.cart_err.count else None,
            "tail_rms_cartesian_error_m": _round(mon.cart_err.tail_rms()),
            "peak_joint_speed_rad_s": [round(float(x), 3) for x in mon.peak_qd],
            "reference": "commanded set point",
            "unmatched_samples": mon.unmatched,
        },
        "nodes": nodes,
        "latency_us": {"sensor_to_torque": mon.latency_percentiles_us()},
        "restarts": sum(n["restarts"] for n in nodes.values()),
        "safety": {
            "events": mon.events,
            "torque_limit_violations": mon.torque_limit_violations,
            "saturation_cycles": mon.saturation_cycles,
            "hold_cycles": mon.hold_cycles,
            "arm_brake_cycles": mon.brake_cycles,
            # The latency supervisor: holds of a starved chain (the run was degraded while they lasted),
            # and the oldest sample a command was published for.
            # Readings SP's comparators rejected (NaN, out of range, a jump from the prediction, too fast):
            # sensor faults, or (before SP predicted over each gap with that gap's gain) a starved SP.
            "sp_rejected_readings": _sp_rejections(sup.gds),
            "overload_events": mon.overload_events,
            "degraded": mon.overload_events > 0,
            "max_command_age_ms": round(mon.max_command_age_ns / 1e6, 3),
        },
        "obstacles": {
            "count": len(cfg["obstacles"]),
            "min_clearance_m": _round(mon.min_clearance_m) if mon.clearance else None,
        },
        "payload": _payload_summary(sup.gds, cfg),
        "sp_requests": _sp_requests(sup.gds),
        "force": mon.force.summary() if mon.force is not None else None,
        "samples_lost": mon.lost,
        "servo_digest": mon.servo_digest.hexdigest(),
        "exit_code": exit_code,
        "stop_reason": sup.reason,
        "shm_leaked": None,
        "machine": {"cpus": os.cpu_count(), "platform": sys.platform},
    }
    goals = judge_goals(cfg.get("goals", {}), summary)
    summary["goals"] = goals
    if goals["diverged"] and summary["exit_code"] == 0:
        summary["exit_code"] = EXIT_DIVERGED
        summary["stop_reason"] = f"{sup.reason}; the run diverged: {goals['diverged_reason']}"
    return summary


def print_summary_table(s: dict[str, Any], out: Any = sys.stdout) -> None:
    tr = s["tracking"]

    def fmt(x: Any, unit: str = "") -> str:
        return "-" if x is None else (f"{x:.3g}{unit}" if isinstance(x, float) else f"{x}{unit}")

    lat = s["latency_us"]["sensor_to_torque"]
    print(
        f"\n{s['robot']} {s['servo_algorithm']} ({s['mode']}): {s['servo_cycles']} servo cycles, "
        f"{s['duration_s']} s simulated in {s['wall_s']} s wall",
        file=out,
    )
    print(
        f"  tracking: joint rms {fmt(tr['rms_joint_error_rad'], ' rad')}, max {fmt(tr['max_joint_error_rad'], ' rad')},"
        f" tail rms {fmt(tr['tail_rms_joint_error_rad'], ' rad')}; tool rms {fmt(tr['rms_cartesian_error_m'], ' m')}",
        file=out,
    )
    if lat:
        print(f"  sensor-to-torque latency: p50 {lat['p50']} us, p99 {lat['p99']} us, max {lat['max']} us", file=out)
    sf = s["safety"]
    print(
        f"  safety: {len(sf['events'])} events, {sf['hold_cycles']} hold cycles, "
        f"{sf['arm_brake_cycles']} arm brake cycles, "
        f"{sf['saturation_cycles']} saturated demands, {sf['torque_limit_violations']} torque-limit violations, "
        f"{sf['sp_rejected_readings']} readings rejected by SP; "
        f"restarts {s['restarts']}",
        file=out,
    )
    req = s.get("sp_requests") or {}
    if req.get("set") or req.get("td_feedback"):  # (the config's one request is the default mode)
        print(
            f"  SP requests (§2.1): {req.get('config', 0)} from the config, {req.get('set', 0)} from nasrem set, "
            f"{req.get('td_feedback', 0)} from TD's feedback (sp.retune)",
            file=out,
        )
    if sf["degraded"]:
        print(
            f"  DEGRADED: {sf['overload_events']} overload holds (the servo chain was starved); "
            f"oldest sample commanded {sf['max_command_age_ms']} ms",
            file=out,
        )
    print(
        f"  {'node':12s} {'cycles':>8s} {'misses':>7s} {'miss%':>7s} {'maxrow':>6s} "
        f"{'late p50/p99/max us':>22s} {'compute p50/p99/max us':>24s}",
        file=out,
    )
    for name, n in s["nodes"].items():
        lt, cp = n["lateness_us"], n["compute_us"]
        print(
            f"  {name:12s} {n['cycles']:8d} {n['misses']:7d} {100 * n['miss_rate']:6.2f}% "
            f"{n['max_consecutive_misses']:6d} {lt['p50']:7.0f}/{lt['p99']:6.0f}/{lt['max']:7.0f} "
            f"{cp['p50']:8.0f}/{cp['p99']:6.0f}/{cp['max']:7.0f}",
            file=out,
        )
    g = s.get("goals")
    if g is not None:
        judged = ", ".join(g["checks"]) or "none this run could judge"
        if g["diverged"]:
            print(f"  goals: DIVERGED ({g['diverged_reason']}): a failed run", file=out)
        elif g["met"]:
            print(f"  goals: met ({judged})", file=out)
        else:
            print(f"  goals: MISSED: {'; '.join(g['missed'])}", file=out)
