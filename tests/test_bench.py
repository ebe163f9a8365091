"""`nasrem bench`: its pieces on small sample sizes (the figures themselves are in docs/benchmarks.md).

Timings on this shared machine are noisy, so nothing here asserts a time: only that each measurement
runs, measures what it says (the bare kinematics match the node's), and reports its fields.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from nasrem.bench import (
    GOALS,
    SERVO_CHAIN,
    bench_kinematics,
    bench_lockstep,
    bench_node_cycles,
    bench_realtime,
    bench_viewer,
    evaluate_goals,
    format_viewer,
    parse_cyclictest,
)
from nasrem.config import load_config
from nasrem.gds.cleanup import find_orphans
from nasrem.inprocess import InProcessNodeSet

ROOT = Path(__file__).resolve().parents[1]
PUMA = ROOT / "configs" / "puma.yaml"
PANDA = ROOT / "configs" / "panda_redundant.yaml"

CYCLICTEST_OUTPUT = """# /dev/cpu_dma_latency set to 0us
# Histogram
000000 000000
000001 000000
000050 000080
000060 000015
000120 000004
001500 000001
# Total: 000000100
# Min Latencies: 00050
# Avg Latencies: 00056
# Max Latencies: 01500
# Histogram Overflows: 00000
"""


def my_segments() -> set[str]:
    mine = f"nasrem_{os.getpid()}_"
    return {n for n in os.listdir("/dev/shm") if n.startswith(mine)} | {s.name for s in find_orphans(grace_s=0.0)}


def test_cyclictest_histogram_is_parsed() -> None:
    r = parse_cyclictest(CYCLICTEST_OUTPUT)
    assert r == {"samples": 100, "p50_us": 50.0, "p99_us": 120.0, "max_us": 1500.0, "over_1ms": 1}
    assert parse_cyclictest("cyclictest: command not understood") is None


@pytest.mark.parametrize("config", [PUMA, PANDA])
def test_kinematics_bench_runs_the_real_node_and_the_bare_math_agrees(config: Path) -> None:
    before = my_segments()
    r = bench_kinematics(load_config(config), rounds=3, inner=10)
    assert all(r["bare_matches_node"].values()), r
    assert r["node_cycle_us"] > 0 and r["bare_us"] > 0 and r["ratio"] > 0
    assert r["runtime_bookkeeping_us"] > 0
    # The floor is the bare math plus a read and a publish the node really made.
    assert r["read_us"] > 0 and r["publish_us"] > 0 and r["floor_vs_bare_lapack"] > 1.0
    assert my_segments() == before


def test_in_process_node_set_steps_every_node_and_cleans_up() -> None:
    before = my_segments()
    r = bench_node_cycles(load_config(PUMA), ticks=120, warmup=30)
    for name in (*SERVO_CHAIN, "arm"):
        assert r["nodes"][name]["cycles"] == 120
    assert r["nodes"]["dynamics"]["cycles"] == 10  # every 12 ms
    assert r["servo_chain_p50_us"] > 0
    # the second pass, paced at the servo rate, measured the same nodes
    assert set(r["paced_p50_us"]) == set(r["nodes"]) and all(v > 0 for v in r["paced_p50_us"].values())
    assert my_segments() == before


def in_process_order(config: Path, tick: int) -> list[str]:
    with InProcessNodeSet(load_config(config)) as ns:
        for k in range(tick + 1):
            ns.step(k)
        return ns.last_order


def test_in_process_node_set_runs_a_tick_in_the_lockstep_plans_order() -> None:
    # joint-space computed torque: arm -> SP -> executor, the supports after it (tests/test_servo_chain.py)
    order = in_process_order(PUMA, 120)  # the dynamics and the coordinator are due at tick 120 too
    assert order.index("arm") < order.index("sp") < order.index("executor") < order.index("kinematics")
    assert order.index("executor") < order.index("dynamics")
    assert order.index("kinematics") < order.index("coordinator") and order.index("dynamics") < order.index(
        "coordinator"
    )
    # a Cartesian law waits for the kinematics of the same sample
    order = in_process_order(PUMA.parent / "puma_cartesian.yaml", 120)
    assert order.index("arm") < order.index("sp") < order.index("kinematics") < order.index("executor")


@pytest.mark.slow
def test_lockstep_rate_excludes_start_up() -> None:
    r = bench_lockstep(load_config(PUMA), duration_s=0.6, repeats=1)
    run = r["runs"][0]
    assert run["exit_code"] == 0 and run["servo_cycles"] == 601
    assert run["measured_ticks"] > 0 and run["measured_s"] < run["wall_s_with_startup"]
    assert r["cycles_per_s"]["median"] > 0


@pytest.mark.slow
def test_realtime_bench_measures_the_executor_next_to_its_references() -> None:
    r = bench_realtime(load_config(PUMA), duration_s=1.5, repeats=1)
    run = r["runs"][0]
    assert run["exit_code"] in (0, 1)  # 1: the run diverged on a starved host (a failed run, and said so)
    assert run["executor_lateness_us"]["p99"] > 0
    assert run["python_sleep_loop"] and run["python_sleep_loop"]["samples"] > 100
    if shutil.which("cyclictest"):
        assert r["reference"] == "cyclictest", run.get("cyclictest_error")
        assert run["cyclictest"]["samples"] > 100
    else:
        assert r["reference"] == "python_sleep_loop"
    assert not math.isnan(r["ratio_lateness_p99"]["median"])
    assert set(r["servo_compute_p50_us"]) == set(SERVO_CHAIN)


def test_goals_say_met_missed_and_how_far_off() -> None:
    spread = {"median": 0.01}
    report = {
        "ratios": {
            "wm_kinematics_vs_pinocchio": 3.0,
            "gds_handoff_vs_pipe": 0.5,
            "gds_handoff_vs_python_futex": 1.2,
            "gds_spin_handoff_vs_pipe": 0.1,
            "wm_kinematics_vs_bare_lapack": 1.95,
            "viewer_on_vs_off_s2t_p99": 1.05,
            "lateness_p99_vs_cyclictest": 4.0,
            "lockstep_vs_inprocess": 0.4,
            "lockstep_cycles_x_probe_ns": 500_000,
        },
        "lockstep_cycles_per_s": 2500.0,
        "realtime": {
            "executor_miss_rate": spread,
            "executor_max_consecutive_misses": {"median": 3},
            "sensor_to_torque_p99_us": {"median": 900.0},
        },
        "servo_python_us_p50": {"realtime_max_node": 60.0},
        "adaptation": {"adaptive_vs_known": 1.01, "none_vs_adaptive": 2.0},
    }
    goals = {g["figure"]: g for g in evaluate_goals(report)}
    assert goals["adaptation.adaptive_vs_known"]["met"] is True
    assert goals["adaptation.none_vs_adaptive"]["met"] is False
    assert set(goals) == set(GOALS)
    # The unreachable quarter of a Pipe round trip is no goal any more: the floor is Python's own futex.
    assert "ratios.gds_handoff_vs_pipe" not in goals
    assert goals["ratios.gds_handoff_vs_python_futex"]["met"] is True
    assert goals["ratios.gds_spin_handoff_vs_pipe"]["off_by"] == pytest.approx(2.0)
    assert goals["ratios.wm_kinematics_vs_bare_lapack"]["off_by"] == pytest.approx(1.5)
    assert goals["ratios.viewer_on_vs_off_s2t_p99"]["met"] is True
    assert goals["ratios.viewer_on_vs_off_miss_rate"]["met"] is None, "not measured: no verdict"
    assert goals["ratios.wm_kinematics_vs_pinocchio"]["met"] is False
    assert goals["ratios.wm_kinematics_vs_pinocchio"]["off_by"] == pytest.approx(2.0)
    assert goals["lockstep_cycles_per_s"]["off_by"] == pytest.approx(2.0)
    assert goals["realtime.executor_miss_rate"]["met"] is False
    assert goals["realtime.executor_max_consecutive_misses"]["met"] is True
    assert goals["ratios.lockstep_vs_inprocess"]["met"] is False
    assert goals["ratios.lockstep_vs_inprocess"]["off_by"] == pytest.approx(2.0)
    assert goals["ratios.lockstep_cycles_x_probe_ns"]["met"] is True


def test_the_interpreter_probe_times_a_bare_loop() -> None:
    from nasrem.bench.machine import interpreter_probe_ns

    ns = interpreter_probe_ns(20_000, 3)
    assert 0.1 < ns < 10_000  # [ns per iteration]: any host, however loaded


@pytest.mark.parametrize(
    ("args", "fragment"),
    [(["no/such.yaml"], "no such config file"), ([str(PUMA), "--repeats", "0"], "--repeats: must be >= 1")],
)
def test_bench_command_line_errors_exit_2_with_one_line(args: list[str], fragment: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "nasrem", "bench", *args], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_viewer_cost_is_measured_side_by_side() -> None:
    before = my_segments()
    v = bench_viewer(load_config(PUMA), 1.5, 1)
    assert my_segments() == before
    assert v["measured"] and len(v["runs"]["off"]) == len(v["runs"]["on"]) == 1 == v["pairs"]
    assert v["on_vs_off_s2t_p99"] > 0 and v["on_vs_off_miss_rate"] > 0
    assert "viewer_node" in v["runs"]["on"][0] and "viewer_node" not in v["runs"]["off"][0]
    assert v["runs"]["on"][0]["viewer_node"]["cycles"] > 0
    assert set(v["chain"]) == {"arm", *SERVO_CHAIN}
    for figures in v["chain"].values():
        assert set(figures) == {"lateness_p99_us", "compute_p99_us", "misses"}
    text = "\n".join(format_viewer(v))
    assert "viewer off -> on" in text and "executor" in text
    assert bench_viewer(load_config(PUMA), 0.0, 1) == {"measured": False, "note": "no run length given"}


def test_the_bridge_bench_refuses_runs_too_short_for_its_commands() -> None:
    from nasrem.bench.bridge import check_duration
    from nasrem.errors import NasremError

    check_duration(15.0, 10)
    with pytest.raises(NasremError, match="--duration 8 s is too short for 10 commands: at least 12 s"):
        check_duration(8.0, 10)


def test_each_lockstep_run_is_set_against_the_references_around_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """The host's speed moves between the runs: run i's ratio uses the in-process rates and probes taken
    just before and just after it, and the reported ratios are the medians over the runs."""
    from nasrem.bench import runner
    from nasrem.bench.goals import BenchPlan

    references = iter([1000.0, 2000.0, 3000.0, 4000.0])
    probes = iter([100.0, 80.0, 60.0, 40.0])
    rates = iter([900.0, 1500.0, 3150.0])
    monkeypatch.setattr(runner, "_one_process_ticks_per_s", lambda cfg, ticks: next(references))
    monkeypatch.setattr(runner, "interpreter_probe_ns", lambda: next(probes))
    monkeypatch.setattr(runner, "bench_lockstep", lambda cfg, s, n: {"runs": [{"cycles_per_s": next(rates)}]})
    ls = runner._bracketed_lockstep({}, BenchPlan.quick())
    assert ls["vs_inprocess"] == [0.6, 0.6, 0.9]  # 900 / 1500, 1500 / 2500, 3150 / 3500
    assert ls["x_probe_ns"] == [81_000, 105_000, 157_500]  # 900 · 90, 1500 · 70, 3150 · 50
    assert ls["cycles_per_s"]["median"] == 1500.0
    assert ls["one_process_ticks_per_s"] == [1000.0, 2000.0, 3000.0, 4000.0]
