"""`nasrem soak`: fault injection on the real node set, and what the system does about it.

* One real-time soak of the PUMA demo (1 kHz, pinned to CPUs 0,1) with every fault kind: the suite
  checks only what holds on any host (it runs, injects, judges and reports every fault, leaves nothing
  behind). How fast it recovers depends on the host: those are the soak's goals
  (:mod:`nasrem.soak.goals`), reported by ``nasrem soak`` and ``make soak``; here they are judged on
  synthetic verdicts, so each goal is shown to be met and missed.
* One lockstep soak with the sensor faults: deterministic, so what a fault does is checked exactly
  (no torque spike, the wrist dropout touches nothing else, every goal met). The process faults'
  lockstep twins are the supervisor's restart tests (tests/test_runtime_supervisor.py), the
  executor's stale-data holds (tests/test_td_kinematics_hold.py), the resume (tests/test_td_resume.py)
  and the arm's watchdog (tests/test_arm_node.py).
* The command-line and parsing tests start no process.

The torque bound around a sensor fault: |τ - the trend of the cycles before| ≤ their noise + 10 % of
the joint's torque limit. A reading error that reached the control law would move τ by about
K_p · A · error: for a 0.5 rad spike on the PUMA, hundreds of N m, i.e. the limit.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from nasrem.config import load_config
from nasrem.errors import ConfigError
from nasrem.gds.cleanup import find_orphans
from nasrem.nodeset import build_node_specs
from nasrem.soak import (
    FaultSpec,
    SoakOptions,
    check_faults,
    parse_cores,
    parse_fault,
    repeat_trajectory,
    run_soak,
)
from nasrem.soak.goals import fault_goals, wrist_stale_within_s

ROOT = Path(__file__).resolve().parents[1]
PUMA = ROOT / "configs" / "puma.yaml"
NODES = ["arm", "sp", "coordinator", "kinematics", "dynamics", "executor"]

#: The CI soak: every fault kind, with time to recover between them (a restart takes 1-3 s here).
#: The sensor faults fall mid-segment of the trajectory (its knots are at 0.5 + 2.25 k s), where the
#: arm moves steadily; at a velocity reversal the friction compensation steps whatever the readings.
FAULTS = [
    "kill:dynamics@3",  # computed torque needs the dynamics terms: the executor holds until they are back
    "stop:dynamics@11:0.6",
    "sensor-nan:joint2@12.9",
    "sensor-spike:joint3@15.1:0.5:0.003",
    "sensor-dropout:wrist@17.3:0.5",
    "stop:kinematics@20:1.5",
    "kill:executor@27",
]
DURATION_S = 34.0


def nasrem_segments() -> set[str]:
    """Segments whose creator is this test process or dead (other test runs share /dev/shm)."""
    mine = f"nasrem_{os.getpid()}_"
    names = {n for n in os.listdir("/dev/shm") if n.startswith(mine)}
    return names | {s.name for s in find_orphans(grace_s=0.0)}


# -- parsing (no processes) ------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "kind", "target", "at", "arg", "joint", "duration"),
    [
        ("kill:kinematics@3", "kill", "kinematics", 3.0, None, None, 0.0),
        ("stop:dynamics@5.5:0.5", "stop", "dynamics", 5.5, 0.5, None, 0.5),
        ("sensor-nan:joint2@4", "sensor-nan", "joint2", 4.0, None, 1, 0.01),
        ("sensor-nan:joint1@4:0.05", "sensor-nan", "joint1", 4.0, 0.05, 0, 0.05),
        ("sensor-spike:joint3@6:0.5", "sensor-spike", "joint3", 6.0, 0.5, 2, 0.0),
        ("sensor-spike:joint3@6:-0.5:0.003", "sensor-spike", "joint3", 6.0, -0.5, 2, 0.003),
        ("sensor-dropout:wrist@8:0.5", "sensor-dropout", "wrist", 8.0, 0.5, None, 0.5),
    ],
)
def test_fault_forms_parse(
    text: str, kind: str, target: str, at: float, arg: float | None, joint: int | None, duration: float
) -> None:
    f = parse_fault(text)
    assert (f.kind, f.target, f.at_s, f.arg, f.joint) == (kind, target, at, arg, joint)
    assert f.duration_s == pytest.approx(duration)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("explode:kinematics@3", "unknown kind 'explode'"),
        ("kill:kinematics", "expected TARGET@T"),
        ("kill:kinematics@soon", "time T 'soon' is not a number"),
        ("kill:kinematics@-1", "must be >= 0"),
        ("kill:kinematics@3:2", "kill takes no argument"),
        ("stop:dynamics@3", "stop needs the stop length"),
        ("sensor-nan:elbow@3", "is not jointN"),
        ("sensor-nan:joint0@3", "is not jointN"),
        ("sensor-spike:joint2@3", "needs the spike size"),
        ("sensor-dropout:joint2@3:1", "applies to the wrist"),
        ("sensor-dropout:wrist@3", "needs the dropout length"),
        ("sensor-nan:joint2@3:nan", "must be finite"),
    ],
)
def test_bad_faults_are_config_errors_naming_the_fault(text: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_fault(text)
    assert e.value.key == "--fault"
    assert repr(text) in str(e.value) and fragment in str(e.value)


def test_faults_are_checked_against_the_run() -> None:
    def check(*texts: str) -> list[FaultSpec]:
        return check_faults([parse_fault(t) for t in texts], NODES, 6, 1000.0, 20.0)

    assert [f.at_s for f in check("kill:sp@5", "kill:arm@2")] == [2.0, 5.0]
    with pytest.raises(ConfigError, match="no node 'avoidance' in this run; nodes are arm, sp"):
        check("kill:avoidance@3")
    with pytest.raises(ConfigError, match=r"the robot has joints 1\.\.6"):
        check("sensor-nan:joint7@3")
    with pytest.raises(ConfigError, match="not inside the soak"):
        check("kill:sp@20")
    with pytest.raises(ConfigError, match="sensor faults need a gap"):
        check("sensor-dropout:wrist@3:1", "sensor-nan:joint1@3.5")


def test_cores_must_exist() -> None:
    assert parse_cores("0") == [0]
    with pytest.raises(ConfigError, match="--cores"):
        parse_cores("0,x")
    with pytest.raises(ConfigError, match="CPU 999 is not available"):
        parse_cores("999")


def test_trajectory_is_repeated_to_fill_the_soak() -> None:
    cfg = load_config(PUMA)
    traj = cfg["td"]["trajectory"]
    n0 = len(traj["waypoints"])
    assert repeat_trajectory(cfg, 60.0)
    assert len(traj["waypoints"]) == len(traj["segment_s"]) + 1
    assert 2 * traj["dwell_s"] + sum(traj["segment_s"]) >= 60.0
    assert traj["waypoints"][:n0] == load_config(PUMA)["td"]["trajectory"]["waypoints"]
    assert not repeat_trajectory(cfg, 5.0)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--fault", "kill:kinematics"], "--fault: 'kill:kinematics': expected TARGET@T"),
        (["--fault", "kill:avoidance@3"], "no node 'avoidance' in this run"),
        (["--duration", "-1"], "--duration: must be > 0"),
        (["--cores", "7,8,9"], "--cores: CPU 7 is not available"),
        (["--rerun", "bogus"], "--rerun"),
    ],
)
def test_soak_command_line_errors_exit_2_with_one_line(args: list[str], fragment: str) -> None:
    before = nasrem_segments()
    proc = subprocess.run(
        [sys.executable, "-m", "nasrem", "soak", str(PUMA), "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert nasrem_segments() == before


def test_long_soak_schedule_fits_the_restart_budget() -> None:
    """scripts/soak_long.py: a process fault in every 60 s block, sensor faults in every block, and no
    node restarted more often than the supervisor's windowed budget allows (3 in 60 s)."""
    import importlib.util

    from nasrem.runtime.spec import RestartPolicy

    spec = importlib.util.spec_from_file_location("soak_long", ROOT / "scripts" / "soak_long.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    faults = [parse_fault(f) for f in module.schedule(str(PUMA), 1800.0)]
    process = [f for f in faults if f.is_process]
    assert len(process) == 29 and len(faults) - len(process) == 90
    policy = RestartPolicy()
    assert policy.restart_window_s is not None
    for node in {f.target for f in process}:
        times = sorted(f.at_s for f in process if f.target == node)
        for i, t in enumerate(times):
            in_window = [u for u in times[: i + 1] if t - u < policy.restart_window_s]
            assert len(in_window) <= policy.max_restarts, (node, times)


# -- the soak --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def soak() -> dict[str, Any]:
    before = nasrem_segments()
    cfg = load_config(PUMA)
    options = SoakOptions(duration_s=DURATION_S, faults=[parse_fault(t) for t in FAULTS], cores=[0, 1])
    summary = run_soak(cfg, options, quiet=True)
    summary["_segments_left"] = sorted(nasrem_segments() - before)
    return summary


def fault(soak: dict[str, Any], text: str) -> dict[str, Any]:
    return next(f for f in soak["faults"] if f["fault"] == text)


@pytest.mark.slow
def test_realtime_soak_runs_injects_every_fault_reports_its_fields_and_leaves_nothing(soak: dict[str, Any]) -> None:
    """What holds on any host: the soak ran to its end, injected every fault, judged each one and
    reported every field; nothing is left in /dev/shm. How well and how fast it recovered depends on
    the host's speed: those are the soak's goals (``make soak``), judged below on synthetic verdicts."""
    assert soak["mode"] == "realtime" and soak["soak"]["cores"] == [0, 1]
    assert soak["stop_reason"]
    assert isinstance(soak["rss_growth_ratio"], float) and soak["rss_growth_ratio"] > 0
    names = {s.name for s in build_node_specs(load_config(PUMA))}
    assert soak["rss"]["per_node_kb"].keys() == names
    assert soak["faults_injected"] == len(FAULTS) == len(soak["faults"])
    assert isinstance(soak["faults_recovered"], int) and isinstance(soak["restarts"], int)
    assert "torque_limit_violations" in soak["safety"]
    assert "tail_rms_joint_error_rad" in soak["tracking"]
    for name in names:
        assert {"miss_rate", "max_consecutive_misses"} <= set(soak["nodes"][name])
    for f in soak["faults"]:
        assert {"fault", "injected_at_s", "actions", "recovered", "recovery_s", "executor", "tracking"} <= set(f), f
    # Every check and goal is reported with its value; each fault has its goals.
    for name, c in soak["checks"].items():
        assert isinstance(c["ok"], bool) and "value" in c and isinstance(c["safety"], bool), name
    for text in FAULTS:
        assert any(k.startswith(f"{text}: ") for k in soak["checks"]), text
    assert soak["shm_leaked"] is False and soak["_segments_left"] == []


# -- the goals of each fault kind, judged on synthetic verdicts (what `make soak` reports) --------
HANG_S = 1.0


def goals(verdict: dict[str, Any]) -> dict[str, bool]:
    cfg = load_config(PUMA)
    out = fault_goals([{"injected_at_s": 1.0, "duration_s": None, **verdict}], cfg, lambda name: HANG_S)
    return {k.split(": ", 1)[1]: v["ok"] for k, v in out.items()}


KILL_DYNAMICS: dict[str, Any] = {
    "fault": "kill:dynamics@3",
    "kind": "kill",
    "target": "dynamics",
    "supervisor": {
        "restarted": True,
        "pid_before": 10,
        "pid_after": 11,
        "running_on_stale_data_cycles": 0,
        "data_fresh_again_after_s": 1.5,
    },
    "executor": {"held": True, "first_hold_after_s": 0.04, "resumed_after_s": 1.6},
    "tracking": {"peak_speed_rad_s": [0.3, 0.1], "commanded_peak_speed_rad_s": [0.25, 0.05]},
}


def test_a_killed_support_meets_its_goals_when_restarted_held_in_time_and_resumed_gently() -> None:
    assert goals(KILL_DYNAMICS) == dict.fromkeys(
        ["restarted", "no cycle on stale data", "held in time", "resumed once fresh", "resume does not rush"], True
    )


@pytest.mark.parametrize(
    ("part", "change", "missed"),
    [
        ("supervisor", {"pid_after": 10}, "restarted"),
        ("supervisor", {"running_on_stale_data_cycles": 3}, "no cycle on stale data"),
        ("executor", {"first_hold_after_s": 0.2}, "held in time"),  # dynamics: 4 x 12 ms + 12 ms = 60 ms
        ("executor", {"resumed_after_s": 1.9}, "resumed once fresh"),
        ("executor", {"resumed_after_s": 1.4}, "resumed once fresh"),
        ("tracking", {"peak_speed_rad_s": [0.3, 0.31]}, "resume does not rush"),  # 1.5 x 0.2 rad/s
    ],
)
def test_a_killed_support_misses_the_goal_that_was_not_met(part: str, change: dict[str, Any], missed: str) -> None:
    verdict = {**KILL_DYNAMICS, part: {**KILL_DYNAMICS[part], **change}}
    got = goals(verdict)
    assert [k for k, ok in got.items() if not ok] == [missed], got


def test_a_short_stop_is_seen_by_its_heartbeat_and_a_long_one_restarted_after_the_hang_timeout() -> None:
    short: dict[str, Any] = {
        "fault": "stop:dynamics@11:0.6",
        "kind": "stop",
        "target": "dynamics",
        "duration_s": 0.6,
        "supervisor": {"heartbeat_stale_after_s": 0.15, "restarted": False},
        "executor": {"held": False},
    }
    assert goals(short) == {"stale heartbeat seen": True, "not restarted": True}
    assert goals({**short, "supervisor": {"heartbeat_stale_after_s": 0.5, "restarted": True}}) == {
        "stale heartbeat seen": False,
        "not restarted": False,
    }
    long: dict[str, Any] = {  # the kinematics: the PUMA demo's joint-space law runs on without them
        "fault": "stop:kinematics@20:1.5",
        "kind": "stop",
        "target": "kinematics",
        "duration_s": 1.5,
        "executor": {"held": False},
    }
    for noticed, ok in [(1.05, True), (0.85, False), (1.6, False)]:
        sup = {"restarted": True, "pid_before": 1, "pid_after": 2, "noticed_after_s": noticed}
        assert goals({**long, "supervisor": sup}) == {"restarted": True, "hang noticed": ok}, noticed


def test_a_dead_executor_is_judged_by_the_age_of_the_command_the_arm_applies() -> None:
    limit = load_config(PUMA)["plant"]["command_timeout_cycles"]
    f = {"fault": "kill:executor@27", "kind": "kill", "target": "executor"}
    assert goals({**f, "tracking": {"max_command_age_ticks": limit}}) == {"arm brakes on the watchdog": True}
    assert goals({**f, "tracking": {"max_command_age_ticks": limit + 1}}) == {"arm brakes on the watchdog": False}


def test_sensor_fault_goals() -> None:
    spike: dict[str, Any] = {
        "fault": "sensor-spike:joint3@15.1:0.5",
        "kind": "sensor-spike",
        "target": "joint3",
        "sp": {
            "samples_seen": 3,
            "rejected_readings": 3,
            "other_joints_invalid_samples": 0,
            "sp_fault_cycles": 0,
            "max_position_error_rad": 0.002,
        },
        "executor": {"held": False},
        "torque": {"limit_violations": 0, "checked": True, "within_bound": True},
    }
    assert all(goals(spike).values()) and len(goals(spike)) == 6
    leaked = {**spike, "sp": {**spike["sp"], "rejected_readings": 2, "max_position_error_rad": 0.4}}
    assert [k for k, ok in goals(leaked).items() if not ok] == [
        "every corrupted reading rejected",
        "SP output near the truth",
    ]
    drop: dict[str, Any] = {
        "fault": "sensor-dropout:wrist@17.3:0.5",
        "kind": "sensor-dropout",
        "target": "wrist",
        "duration_s": 0.5,
        "sp": {
            "wrist_stale_after_s": 0.011,
            "wrist_valid_again_after_s": 0.52,
            "joints_invalid_samples": 0,
            "sp_fault_cycles": 0,
        },
        "executor": {"held": False},
        "tracking": {"rms_before": 0.001, "rms_during": 0.004},
    }
    assert all(goals(drop).values()) and len(goals(drop)) == 4
    late = {
        **drop,
        "sp": {**drop["sp"], "wrist_valid_again_after_s": 0.6},
        "tracking": {"rms_before": 0.01, "rms_during": 0.05},
    }
    assert [k for k, ok in goals(late).items() if not ok] == ["wrist valid again", "tracking as before"]


@pytest.fixture(scope="module")
def lockstep_soak() -> dict[str, Any]:
    options = SoakOptions(
        duration_s=8.0,
        faults=[
            parse_fault("sensor-nan:joint2@3.875"),
            parse_fault("sensor-dropout:wrist@1.4:0.5"),
            parse_fault("sensor-spike:joint3@6.125:0.5"),
        ],
        lockstep=True,
    )
    return run_soak(load_config(PUMA), options, quiet=True)


@pytest.mark.slow
@pytest.mark.parametrize("text", ["sensor-nan:joint2@3.875", "sensor-spike:joint3@6.125:0.5"])
def test_nan_and_spike_readings_never_produce_a_torque_spike(lockstep_soak: dict[str, Any], text: str) -> None:
    """Lockstep: no scheduling noise, so the torque around the fault shows what the fault alone does."""
    assert lockstep_soak["exit_code"] == 0, lockstep_soak["stop_reason"]
    f = fault(lockstep_soak, text)
    sp, tq = f["sp"], f["torque"]
    assert sp["samples_seen"] == sp["rejected_readings"] == sp["fault_samples"]
    assert sp["other_joints_invalid_samples"] == 0 and sp["sp_fault_cycles"] == 0
    assert sp["max_position_error_rad"] <= 0.01 and not f["executor"]["held"]
    assert tq["checked"] and tq["excluded_cycles"] == 0, tq
    # |τ - trend of the 100 cycles before| <= their noise + 10 % of the torque limit, every joint.
    # (A 0.5 rad spike moves τ by < 1 % of the limit; a 10 ms NaN by up to ~8 % on the faulted joint,
    # when the readings return and the filter corrects its coasted velocity.)
    assert tq["within_bound"], tq
    assert tq["max_deviation_of_limit"] < 0.10, tq
    assert tq["limit_violations"] == 0
    assert f["recovered"], f


@pytest.mark.slow
def test_wrist_dropout_degrades_force_based_functions_only(lockstep_soak: dict[str, Any]) -> None:
    f = fault(lockstep_soak, "sensor-dropout:wrist@1.4:0.5")
    sp = f["sp"]
    # The wrist record goes STALE/invalid after SP's dropout limit (10 ms) and comes back.
    assert sp["wrist_stale_after_s"] is not None and sp["wrist_stale_after_s"] <= 0.02
    assert sp["wrist_valid_again_after_s"] is not None and sp["wrist_valid_again_after_s"] <= 0.55
    # Nothing else: joint readings valid, no SP fault, no hold, and tracking as before (a wrench that
    # leaked into the control law would throw the arm off by far more).
    assert sp["joints_invalid_samples"] == 0 and sp["sp_fault_cycles"] == 0
    assert not f["executor"]["held"]
    tr = f["tracking"]
    assert tr["rms_during"] <= max(3 * tr["rms_before"], 0.01), tr
    assert f["recovered"], f
    # The goals `make soak` judges in real time hold here, in lockstep.
    met = {k: c["ok"] for k, c in lockstep_soak["checks"].items() if not c["safety"] and ": " in k}
    assert met and all(met.values()), met


@pytest.mark.slow
def test_a_wrist_dropout_read_at_every_tenth_sample_is_marked_stale_within_its_goal() -> None:
    """configs/puma_force_idle.yaml, no force segment: World Modeling asks SP for every 10th wrist
    reading, so a dropout is noticed up to 18 samples later than at every reading (38 ms, not 20).
    One sample after a reading, it is noticed at the reading due 9 samples later plus the 10 ms."""
    cfg = load_config(ROOT / "configs" / "puma_force_idle.yaml")
    assert wrist_stale_within_s(cfg) == pytest.approx(0.038) and wrist_stale_within_s(load_config(PUMA)) == 0.02
    options = SoakOptions(duration_s=3.0, faults=[parse_fault("sensor-dropout:wrist@1.401:0.5")], lockstep=True)
    soak = run_soak(cfg, options, quiet=True)
    f = fault(soak, "sensor-dropout:wrist@1.401:0.5")
    assert f["sp"]["wrist_stale_after_s"] == 0.019, f["sp"]
    met = {k: c["ok"] for k, c in soak["checks"].items() if not c["safety"] and ": " in k}
    assert met and all(met.values()), met


# -- SP across missed samples (in process: the real arm and SP nodes on a real segment) -----------
def _sp_velocity_error_after(gap: str) -> tuple[float, float]:
    """SP's velocity error [rad/s] against the plant's true velocity after 200 ticks of the unpowered arm
    falling (joint 2 reaches about 1 rad/s), then after a gap: ``sp`` (SP misses two samples) or
    ``arm`` (the arm was late: tick 200 skipped while its plant advanced one period)."""
    from nasrem.inprocess import InProcessNodeSet

    with InProcessNodeSet(load_config(PUMA), "lockstep", names=("arm", "sp")) as ns:
        hw, js = ns.gds.reader("hw.sensors"), ns.gds.reader("sp.joint_state")
        h, j = hw.new_value(), js.new_value()

        def velocity_error() -> float:
            hw.read(h)
            js.read(j)
            assert int(h["tick"]) == int(j["src_tick"])
            return float(abs(j["qd"] - h["qd_true"]).max())

        for k in range(200):
            ns.step(k)
        before = velocity_error()
        if gap == "sp":
            ns.step(200, only={"arm"})
            ns.step(201, only={"arm"})
            ns.step(202)
        else:
            ns.step(201)
        return before, velocity_error()


@pytest.mark.parametrize(
    ("gap", "what"), [("sp", "two skipped samples"), ("arm", "the arm skipped a tick")], ids=["sp-misses", "arm-skips"]
)
def test_sp_velocity_estimate_is_not_kicked_by_a_gap(gap: str, what: str) -> None:
    before, after = _sp_velocity_error_after(gap)
    assert before < 0.01
    assert after < 0.05, f"SP's velocity estimate is {after:.3g} rad/s off after {what}"


def test_stale_kinematics_count_only_where_the_command_uses_them() -> None:
    """The PUMA demo's joint-space law runs on without the kinematics (no goal on it); a Cartesian law
    must not run a cycle on stale kinematics."""
    verdict = {
        "fault": "kill:kinematics@5",
        "kind": "kill",
        "target": "kinematics",
        "injected_at_s": 5.0,
        "duration_s": None,
        "supervisor": {"restarted": True, "pid_before": 1, "pid_after": 2, "running_on_stale_data_cycles": 40},
        "executor": {"held": False},
    }
    for config, judged in (("puma.yaml", False), ("puma_cartesian.yaml", True)):
        cfg = load_config(ROOT / "configs" / config)
        got = fault_goals([verdict], cfg, lambda name: HANG_S)
        stale = [c["ok"] for k, c in got.items() if k.endswith("no cycle on stale data")]
        assert stale == ([False] if judged else []), (config, got)
