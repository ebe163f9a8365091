"""The node set end to end: `nasrem run` in lockstep and real time, bad configs, clean shared memory."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from nasrem.config import load_config
from nasrem.run import run

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def nasrem_segments(pid: int | None = None) -> set[str]:
    """Segments created by this test process (or by ``pid``): other test runs share /dev/shm."""
    mine = f"nasrem_{pid or os.getpid()}_"
    return {n for n in os.listdir("/dev/shm") if n.startswith(mine)}


def lockstep(config: str, duration_s: float, overrides: list[str] | None = None) -> dict:
    cfg = load_config(CONFIGS / config, overrides)
    cfg["clock"] = "lockstep"
    return run(cfg, duration_s, quiet=True)


@pytest.mark.slow
def test_lockstep_run_counts_every_cycle_and_cleans_up() -> None:
    before = nasrem_segments()
    s = lockstep("puma.yaml", 1.0)
    assert s["exit_code"] == 0, s["stop_reason"]
    assert s["servo_cycles"] == 1001 and s["arm_samples"] == 1001
    assert s["samples_lost"] == {"hist.hw": 0, "hist.servo": 0}
    assert set(s["nodes"]) == {
        "l2",
        "operator",
        "prim",
        "arm",
        "sp",
        "coordinator",
        "kinematics",
        "dynamics",
        "executor",
    }
    assert s["nodes"]["executor"]["cycles"] == 1001
    assert s["nodes"]["dynamics"]["cycles"] == 84  # ticks 0, 12, ..., 996
    assert s["safety"]["torque_limit_violations"] == 0
    assert s["safety"]["hold_cycles"] == 0
    assert s["shm_leaked"] is False
    assert nasrem_segments() == before


@pytest.mark.slow
def test_two_lockstep_runs_are_bit_identical() -> None:
    a = lockstep("puma.yaml", 0.6)
    b = lockstep("puma.yaml", 0.6)
    assert a["servo_cycles"] == b["servo_cycles"] == 601
    assert a["servo_digest"] == b["servo_digest"]
    assert a["tracking"] == b["tracking"]


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        ("td.servo_algorithm=magic", "td.servo_algorithm: 'magic' is not one of"),
        ("wm.dynamics.period_s=5", "wm.dynamics.period_s: 5.0 is out of range"),
        ("td.gains.kp=[1, 2]", "td.gains.kp: expected 1 or 6 values"),
        ("robot=r2d2", "unknown robot 'r2d2'"),
        ("td.colour=red", "td.colour: unknown key"),
    ],
)
def test_bad_config_exits_2_with_one_line_and_leaves_nothing(override: str, fragment: str) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "nasrem.cli", "run", str(CONFIGS / "puma.yaml"), "--set", override],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], stderr
    assert "Traceback" not in stderr
    assert nasrem_segments(proc.pid) == set()


def test_yaml_syntax_error_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: puma560\ntd: {servo_algorithm: pd\n")
    proc = subprocess.run([sys.executable, "-m", "nasrem.cli", "run", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2 and "YAML syntax error" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_realtime_run_writes_the_summary(tmp_path: Path) -> None:
    """A real-time run starts, stops, reports every field of its summary and leaves no segment. Only that:
    its figures (cycles, misses, lateness, latency, tracking) depend on the host and are judged by
    `nasrem soak --check` and `nasrem bench`; the lockstep tests above check the behaviour exactly."""
    out = tmp_path / "summary.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "nasrem.cli",
            "run",
            str(CONFIGS / "puma.yaml"),
            "--duration",
            "1.5",
            "--summary",
            str(out),
            "--quiet",
            "--rerun",
            "off",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    s = json.loads(out.read_text())
    # A starved host can make a real-time run diverge: then it must say so and exit 1 (a failed run).
    assert proc.returncode == (1 if s["goals"]["diverged"] else 0), proc.stderr
    for key in ("servo_cycles", "duration_s", "mode", "restarts", "shm_leaked"):
        assert key in s
    assert s["mode"] == "realtime" and s["shm_leaked"] is False
    lat = s["cpu_dma_latency"]  # the PM-QoS request of the run: held (root) or why not
    assert lat["requested_us"] == 0 and lat["held"] == (lat["problem"] is None)
    for key in ("rms_joint_error_rad", "max_joint_error_rad", "tail_rms_joint_error_rad", "rms_cartesian_error_m"):
        assert s["tracking"][key] is not None
    for name in ("executor", "kinematics", "dynamics"):
        n = s["nodes"][name]
        assert {"cycles", "misses", "miss_rate", "max_consecutive_misses"} <= set(n)
        assert {"p50", "p99", "p999", "max"} <= set(n["lateness_us"])
        assert {"p50", "p99", "max"} <= set(n["compute_us"])
    lat = s["latency_us"]["sensor_to_torque"]
    assert lat is not None and lat["p50"] > 0
    assert {"events", "torque_limit_violations"} <= set(s["safety"])
    assert "puma560 computed_torque (realtime)" in proc.stdout


@pytest.mark.slow
def test_the_summary_names_the_robot_and_records_the_overrides() -> None:
    s = lockstep(
        "puma.yaml",
        0.2,
        ["td.servo_algorithm=pd_gravity", "robot=robots/puma560/puma560.yaml", "goals.max_joint_error_rad=0.02"],
    )
    assert s["robot"] == "puma560" and s["robot_source"].endswith("robots/puma560/puma560.yaml")
    assert s["overrides"] == [
        "td.servo_algorithm=pd_gravity",
        "robot=robots/puma560/puma560.yaml",
        "goals.max_joint_error_rad=0.02",
    ]
    assert s["config"].endswith("configs/puma.yaml")
