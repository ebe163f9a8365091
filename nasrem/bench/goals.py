"""What ``nasrem bench`` measures against: each figure's goal, the sections a run takes, and the verdicts."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: The goals, by figure: (comparison, value, text).
GOALS: dict[str, tuple[str, float, str]] = {
    "ratios.wm_kinematics_vs_pinocchio": ("<=", 1.5, "kinematics process within 1.5x of bare Pinocchio"),
    "ratios.wm_kinematics_vs_bare_lapack": (
        "<=",
        1.3,
        "kinematics node within 1.3x of its math as LAPACK calls made bare",
    ),
    # (A blocking hand-off under 1/4 of a Pipe round trip is below the interpreter's own futex wake-up,
    # docs/benchmarks.md; the goal is that floor.)
    "ratios.gds_handoff_vs_python_futex": ("<=", 1.25, "GDS hand-off within 1.25x of a bare Python futex one"),
    "ratios.gds_spin_handoff_vs_pipe": ("<=", 0.05, "a spinning reader's hand-off at most 1/20 of a Pipe round trip"),
    "lockstep_cycles_per_s": (">=", 5000.0, "lockstep at least 5000 servo cycles/s (PUMA)"),
    "ratios.lockstep_vs_inprocess": (">=", 0.8, "the process split nearly free: lockstep at 0.8 of one process"),
    "ratios.lockstep_cycles_x_probe_ns": (
        ">=",
        400_000.0,
        "lockstep cycles/s times the interpreter probe [ns] at least 400000 (5000/s where x += 1 takes 80 ns)",
    ),
    "ratios.lateness_p99_vs_cyclictest": ("<=", 2.0, "executor p99 wake-up lateness within 2x of cyclictest"),
    "realtime.executor_miss_rate": ("<=", 0.005, "executor misses at most 0.5 % of its deadlines"),
    "ratios.viewer_on_vs_off_s2t_p99": ("<=", 1.1, "the viewer recording: s2t p99 within 10 % of --rerun off"),
    "ratios.viewer_on_vs_off_miss_rate": ("<=", 1.1, "the viewer recording: executor misses within 10 % of off"),
    "realtime.executor_max_consecutive_misses": ("<", 20.0, "never 20 misses in a row"),
    "realtime.sensor_to_torque_p99_us": ("<=", 500.0, "p99 sensor-to-torque latency at most 500 us"),
    "servo_python_us_p50": ("<=", 50.0, "servo-side Python work at most 50 us median per cycle"),
    "adaptation.adaptive_vs_known": ("<=", 1.2, "adaptive control tracks within 1.2x of a known payload"),
    "adaptation.none_vs_adaptive": (">=", 3.0, "adaptive control at least 3x better than no payload model"),
}


#: The configuration measured when none is given (the PUMA demo).
DEFAULT_CONFIG = "configs/puma.yaml"


#: The servo-rate nodes between a sensor sample and its torque (the arm stands in for hardware).
SERVO_CHAIN = ("sp", "kinematics", "executor")


@dataclass(frozen=True)
class BenchPlan:
    """How much of each measurement to take (``--quick`` and the full run)."""

    repeats: int
    kin_rounds: int
    kin_inner: int
    node_ticks: int
    handoff_n: int
    lockstep_s: float
    realtime_s: float
    wm_rounds: int
    wm_inner: int
    viewer_s: float
    force_runs: int = 0  # real-time runs of configs/puma_force.yaml (with one lockstep run; 0: none)
    viewer_pairs: int = 3  # alternated viewer off/on pairs
    lockstep_runs: int = 3  # lockstep runs (of lockstep_s simulated each; the rate is their median)

    @classmethod
    def quick(cls) -> BenchPlan:
        # Lockstep: 3 runs of 6 s simulated (~2 s of wall time each), each between two in-process
        # references: one 2 s run measured the rate over half a second of wall time, and single runs
        # against references a run apart gave 0.58-0.95 for the process split's ratio.
        # Viewer: 5 off/on pairs of 3 s: a 3 s run has ~20 executor misses, and the median of 3 pairs'
        # miss-rate ratios went 0.65-1.61 at unchanged code.
        return cls(1, 20, 50, 1500, 200, 6.0, 4.0, 15, 10, 3.0, 1, 5, 3)

    @classmethod
    def full(cls, repeats: int = 3) -> BenchPlan:
        return cls(repeats, 60, 100, 5000, 1000, 8.0, 20.0, 100, 30, 15.0, repeats, max(3, repeats), repeats)


def evaluate_goals(r: dict[str, Any]) -> list[dict[str, Any]]:
    """Each goal of the issue with the measured figure, pass/fail and how far off it is."""
    rt_ = r["realtime"]
    values = {
        "ratios.wm_kinematics_vs_pinocchio": r["ratios"]["wm_kinematics_vs_pinocchio"],
        "ratios.wm_kinematics_vs_bare_lapack": r["ratios"].get("wm_kinematics_vs_bare_lapack"),
        "ratios.gds_handoff_vs_python_futex": r["ratios"].get("gds_handoff_vs_python_futex"),
        "ratios.gds_spin_handoff_vs_pipe": r["ratios"].get("gds_spin_handoff_vs_pipe"),
        "lockstep_cycles_per_s": r["lockstep_cycles_per_s"],
        "ratios.lockstep_vs_inprocess": r["ratios"].get("lockstep_vs_inprocess"),
        "ratios.lockstep_cycles_x_probe_ns": r["ratios"].get("lockstep_cycles_x_probe_ns"),
        "ratios.lateness_p99_vs_cyclictest": r["ratios"]["lateness_p99_vs_cyclictest"],
        "realtime.executor_miss_rate": rt_["executor_miss_rate"]["median"],
        "ratios.viewer_on_vs_off_s2t_p99": r["ratios"].get("viewer_on_vs_off_s2t_p99"),
        "ratios.viewer_on_vs_off_miss_rate": r["ratios"].get("viewer_on_vs_off_miss_rate"),
        "realtime.executor_max_consecutive_misses": rt_["executor_max_consecutive_misses"]["median"],
        "realtime.sensor_to_torque_p99_us": rt_["sensor_to_torque_p99_us"]["median"],
        "servo_python_us_p50": r["servo_python_us_p50"]["realtime_max_node"],
        "adaptation.adaptive_vs_known": r["adaptation"]["adaptive_vs_known"],
        "adaptation.none_vs_adaptive": r["adaptation"]["none_vs_adaptive"],
    }
    out = []
    for key, (op, goal, text) in GOALS.items():
        v = values[key]
        ok = None if v is None or math.isnan(v) else {"<=": v <= goal, ">=": v >= goal, "<": v < goal}[op]
        factor = None if v is None or math.isnan(v) or v == 0 else (v / goal if op != ">=" else goal / v)
        out.append({"figure": key, "goal": f"{op} {goal:g}", "value": v, "met": ok, "off_by": factor, "text": text})
    return out
