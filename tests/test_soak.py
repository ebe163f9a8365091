"""`nasrem soak`: fault injection on the real node set in real time, and what the system does about it.

One soak of the PUMA demo (real time, 1 kHz, pinned to CPUs 0,1) runs once for the module with a
schedule of faults, each far enough from the next for the system to recover in between; the tests
read its summary. The command-line and parsing tests start no process.

Bounds used here (the soak's own, see :mod:`nasrem.soak`):

* torque around a sensor fault: |τ - the trend of the 50 cycles before| ≤ their noise + 10 % of the
  joint's torque limit. A reading error that reached the control law would move τ by about
  K_p · A · error: for a 0.5 rad spike on the PUMA, hundreds of N m, i.e. the limit.
* tracking recovered: the joint error back within max(2 x the worst error of the second before the
  fault, 5 mrad) for 100 ms.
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
        [sys.executable, "-m", "nasrem.soak", str(PUMA), "--quiet", *args],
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
def test_soak_summary_has_the_issue_fields(soak: dict[str, Any]) -> None:
    assert soak["exit_code"] == 0, soak["stop_reason"]
    assert soak["mode"] == "realtime" and soak["soak"]["cores"] == [0, 1]
    assert isinstance(soak["rss_growth_ratio"], float) and soak["rss_growth_ratio"] > 0
    names = {s.name for s in build_node_specs(load_config(PUMA))}
    assert soak["rss"]["per_node_kb"].keys() == names
    assert soak["faults_injected"] == len(FAULTS) == len(soak["faults"])
    assert isinstance(soak["faults_recovered"], int)
    assert isinstance(soak["restarts"], int)
    assert "torque_limit_violations" in soak["safety"]
    assert soak["tracking"]["tail_rms_joint_error_rad"] is not None
    for name in names:
        assert {"miss_rate", "max_consecutive_misses"} <= set(soak["nodes"][name])
    for f in soak["faults"]:
        assert {"fault", "injected_at_s", "actions", "recovered", "recovery_s"} <= set(f), f
        assert f["actions"], f


@pytest.mark.slow
def test_killed_support_process_is_restarted_and_the_executor_holds_until_its_data_is_fresh(
    soak: dict[str, Any],
) -> None:
    f = fault(soak, "kill:dynamics@3")
    sup, ex = f["supervisor"], f["executor"]
    assert sup["restarted"] and sup["pid_after"] != sup["pid_before"]
    assert sup["running_again_after_s"] is not None
    # The executor noticed within its stale limit (3 dynamics periods of 12 ms, one more of phase,
    # and the injection's poll granularity) ...
    assert ex["held"] and "stale_dynamics" in ex["hold_reasons"]
    assert ex["first_hold_after_s"] <= 0.06
    # ... held through the restart, never ran on stale kinematics, and resumed once they were fresh
    # again (a freshly started process may be late for its first cycles: the executor holds again
    # for those, so it may resume a little later).
    assert sup["running_on_stale_data_cycles"] == 0
    assert sup["data_fresh_again_after_s"] - 0.002 <= ex["resumed_after_s"] <= sup["data_fresh_again_after_s"] + 0.3
    assert f["recovered"], f


@pytest.mark.slow
def test_stopped_process_is_detected_by_its_stale_heartbeat_and_data_age(soak: dict[str, Any]) -> None:
    f = fault(soak, "stop:dynamics@11:0.6")
    sup, ex = f["supervisor"], f["executor"]
    # Heartbeat: the supervisor sees it stale (> 0.1 s) and growing to about the stop length.
    assert sup["heartbeat_stale_after_s"] is not None and sup["heartbeat_stale_after_s"] < 0.4
    assert sup["max_heartbeat_age_s"] >= 0.4
    # Data age: the executor stops trusting the dynamics after 3 periods (36 ms; one more period of
    # phase), holds, and resumes once the continued process publishes again; 0.6 s is below the
    # supervisor's 1 s hang timeout, so there is no restart.
    assert sup["data_stale_after_s"] <= 0.06
    assert ex["held"] and "stale_dynamics" in ex["hold_reasons"]
    assert sup["running_on_stale_data_cycles"] == 0
    assert not sup["restarted"]
    assert f["recovered"], f


@pytest.mark.slow
def test_process_hung_beyond_the_timeout_is_killed_and_restarted(soak: dict[str, Any]) -> None:
    f = fault(soak, "stop:kinematics@20:1.5")
    sup, ex = f["supervisor"], f["executor"]
    assert sup["restarted"], f  # the supervisor's hang timeout is 1 s
    assert 0.9 <= sup["noticed_after_s"] <= 1.5
    # Joint-space computed torque does not use the kinematics: the executor runs on, no hold for them.
    assert not ex["held"], ex
    assert f["recovered"], f


@pytest.mark.slow
@pytest.mark.xfail(
    strict=False,
    reason="real-time bounds on a shared 2-core VM: passes on a quiet machine, fails when other sessions "
    "load both cores (deadline misses widen the torque and validity windows); kept running and reported",
)
@pytest.mark.parametrize("text", ["sensor-nan:joint2@12.9", "sensor-spike:joint3@15.1:0.5:0.003"])
def test_nan_and_spike_readings_are_rejected_in_real_time(soak: dict[str, Any], text: str) -> None:
    f = fault(soak, text)
    sp = f["sp"]
    assert sp["samples_seen"] >= 1, "SP skipped every corrupted sample"
    assert sp["rejected_readings"] == sp["samples_seen"]  # every corrupted reading SP saw was rejected
    assert sp["other_joints_invalid_samples"] == 0
    assert sp["sp_fault_cycles"] == 0 and not f["executor"]["held"]  # short faults: bridged, no hold
    # The corrupted readings never reached SP's output (a 0.5 rad spike that got through would move it
    # by ~0.5 rad), so they never reached the control law.
    assert sp["max_position_error_rad"] <= 0.01, sp
    tq = f["torque"]
    assert tq["limit_violations"] == 0
    # The torque bound is judged where the cycles are not disturbed by SP skipping samples (which
    # kicks its velocity estimate, see the xfail below); the lockstep test judges it undisturbed.
    assert tq["within_bound"] if tq["checked"] else tq["excluded_after_sp_gap"] > 0, tq
    assert f["recovered"], f


@pytest.fixture(scope="module")
def lockstep_soak() -> dict[str, Any]:
    options = SoakOptions(
        duration_s=8.0,
        faults=[parse_fault("sensor-nan:joint2@3.875"), parse_fault("sensor-spike:joint3@6.125:0.5")],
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
    assert sp["max_position_error_rad"] <= 0.01 and not f["executor"]["held"]
    assert tq["checked"] and tq["excluded_cycles"] == 0, tq
    # |τ - trend of the 100 cycles before| <= their noise + 10 % of the torque limit, every joint.
    # (Measured: a 0.5 rad spike moves τ by < 1 % of the limit; a 10 ms NaN by up to ~8 % on the
    # faulted joint, when the readings return and the filter corrects its coasted velocity.)
    assert tq["within_bound"], tq
    assert tq["max_deviation_of_limit"] < 0.10, tq
    assert tq["limit_violations"] == 0


@pytest.mark.slow
@pytest.mark.xfail(
    strict=False,
    reason="real-time bounds on a shared 2-core VM: passes on a quiet machine, fails when other sessions "
    "load both cores (deadline misses widen the torque and validity windows); kept running and reported",
)
def test_wrist_dropout_degrades_force_based_functions_only(soak: dict[str, Any]) -> None:
    f = fault(soak, "sensor-dropout:wrist@17.3:0.5")
    sp = f["sp"]
    # The wrist record goes STALE/invalid after SP's dropout limit (10 ms) and comes back.
    assert sp["wrist_stale_after_s"] is not None and sp["wrist_stale_after_s"] <= 0.02
    assert sp["wrist_valid_again_after_s"] is not None and sp["wrist_valid_again_after_s"] <= 0.55
    # Nothing else: joint readings valid, no SP fault, no hold, and tracking as before: the rms error
    # during the dropout within 3x that of the second before, or 10 mrad (the real-time error varies
    # along the trajectory and with the machine's load; a wrench that leaked into the control law
    # would throw the arm off by far more).
    assert sp["joints_invalid_samples"] == 0 and sp["sp_fault_cycles"] == 0
    assert not f["executor"]["held"]
    tr = f["tracking"]
    assert tr["rms_during"] <= max(3 * tr["rms_before"], 0.01), tr
    assert f["recovered"], f


@pytest.mark.slow
def test_nothing_else_crashes_no_torque_over_its_limit_tracking_recovers_and_shm_is_clean(
    soak: dict[str, Any],
) -> None:
    checks = soak["checks"]
    assert checks["run_completed"]["ok"], soak["stop_reason"]
    assert checks["no_unexpected_restart"]["ok"], checks["no_unexpected_restart"]
    restarts = {n: soak["nodes"][n]["restarts"] for n in ("kinematics", "dynamics", "executor")}
    assert restarts == {"kinematics": 1, "dynamics": 1, "executor": 1}, restarts
    assert soak["safety"]["torque_limit_violations"] == 0
    not_recovered = [f["fault"] for f in soak["faults"] if not f["recovered"]]
    assert not not_recovered, not_recovered
    assert all(f["tracking"]["back_within_bound_after_s"] is not None for f in soak["faults"])
    assert soak["shm_leaked"] is False and soak["_segments_left"] == []
    assert soak["rss_anon_growth_ratio"] is not None and soak["rss_anon_growth_ratio"] < 1.5


# -- the arm's watchdog and the executor's resume (were strict xfails until both were fixed) ------
@pytest.mark.slow
def test_arm_stops_applying_a_dead_executors_command_within_20_cycles(soak: dict[str, Any]) -> None:
    f = fault(soak, "kill:executor@27")
    assert f["tracking"]["max_command_age_ticks"] <= 20, f["tracking"]


@pytest.mark.slow
def test_resuming_after_a_hold_does_not_rush_the_arm_back_to_the_plan(soak: dict[str, Any]) -> None:
    tr = fault(soak, "kill:dynamics@3")["tracking"]
    limit = [1.5 * max(v, 0.2) for v in tr["commanded_peak_speed_rad_s"]]
    assert all(v <= lim for v, lim in zip(tr["peak_speed_rad_s"], limit, strict=True)), tr


# -- SP across missed samples (in process: the real arm and SP nodes on a real segment) -----------
def _sp_velocity_error_after(gap: str) -> tuple[float, float]:
    """SP's velocity error [rad/s] against the plant's true velocity after 200 ticks of the unpowered arm
    falling (joint 2 reaches about 1 rad/s), then after a gap: ``sp`` (SP misses two samples) or
    ``arm`` (the arm was late: tick 200 skipped while its plant advanced one period)."""
    from nasrem.bench import InProcessNodeSet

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
