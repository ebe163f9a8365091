"""Recording and replay: a lockstep recording of every shipped configuration replays bit for bit; a
changed setting shows where and by how much; the recording is lossless; bad input is refused clearly."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nasrem.cli import main
from nasrem.config import load_config
from nasrem.hw.arm_node import ArmNode
from nasrem.interfaces.recording import RecordingError, read_recording
from nasrem.replay.source_node import ReplaySourceNode
from nasrem.run import run
from nasrem.run.replay import run_replay

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted(p.name for p in (ROOT / "configs").glob("*.yaml"))
DURATION_S = 0.6


def _record(
    config: str, path: Path, overrides: list[str] | None = None, duration: float = DURATION_S
) -> dict[str, Any]:
    cfg = load_config(ROOT / "configs" / config, overrides or [])
    cfg["clock"] = "lockstep"
    summary = run(cfg, duration, quiet=True, record=path)
    assert summary["exit_code"] == 0, summary["stop_reason"]
    return summary


def test_the_replay_source_declares_the_arms_ports() -> None:
    """The same inputs (the lockstep plan) and outputs (the layout) as the arm; it watches its control too."""
    cfg = load_config(ROOT / "configs" / "puma.yaml")
    source, arm = ReplaySourceNode.declare(cfg), ArmNode.declare(cfg)
    assert source.inputs == arm.inputs and source.outputs == arm.outputs and source.wake_on == arm.wake_on
    assert set(source.watches) == {*arm.watches, "replay.control"}


@pytest.mark.parametrize("config", CONFIGS)
def test_a_lockstep_recording_replays_bit_for_bit(tmp_path: Path, config: str) -> None:
    path = tmp_path / "run.arrow"
    recorded = _record(config, path)
    rec = recorded["recording"]
    # lossless: a row per tick (and the arm's sample before the first), every servo cycle in it
    assert rec["lossless"] and rec["samples"]["servo"] == recorded["servo_cycles"]
    assert rec["rows"] == recorded["servo_cycles"] + 1
    replayed = run_replay(str(path))
    r = replayed["replay"]
    assert r["identical"], r["first_difference"]
    assert r["cycles_compared"] == recorded["servo_cycles"]
    assert replayed["servo_digest"] == recorded["servo_digest"]
    # every node consumed the same version of every input at every cycle
    c = r["consumed"]
    assert c["identical"] and {"sp", "kinematics", "dynamics", "executor"} <= set(c["nodes"]), c


def test_a_run_whose_sp_filter_follows_tds_feedback_replays_bit_for_bit(tmp_path: Path) -> None:
    """sp.retune adds lockstep inputs to the coordinator (TD's set point, SP's state): its requests to
    SP come at the same ticks in the replay (the quiet filter from 0.05 s into the first dwell, the
    configured one at the motion's start), so the replay is identical."""
    path = tmp_path / "run.arrow"
    recorded = _record("puma.yaml", path, ["sp.retune.enabled=true"], duration=0.7)
    assert recorded["sp_requests"] == {"config": 1, "set": 0, "td_feedback": 2}
    replayed = run_replay(str(path))
    assert replayed["replay"]["identical"], replayed["replay"]["first_difference"]
    assert replayed["sp_requests"] == recorded["sp_requests"]


def test_changed_gains_differ_and_say_where(tmp_path: Path) -> None:
    path = tmp_path / "run.arrow"
    _record("puma.yaml", path)
    r = run_replay(str(path), sets=["td.gains.kp=100"])["replay"]
    assert not r["identical"] and r["first_difference"]["record"] == "hist.servo"
    assert r["first_difference"]["field"] in ("tau", "tau_demand")
    assert max(r["max_abs_torque_difference_nm"]) > 0.0
    assert r["differing_cycles"]["servo"]["tau"] == r["cycles_compared"]
    assert "sp" not in r["differing_cycles"]  # open loop: SP reads the same sensors
    # closed loop: the plant follows the changed torques, so SP's state differs too
    rs = run_replay(str(path), sets=["td.gains.kp=100"], resimulate=True)["replay"]
    assert rs["mode"] == "resimulate" and not rs["identical"] and "sp" in rs["differing_cycles"]


def test_from_to_compare_a_window_and_the_cli_exits_by_the_difference(tmp_path: Path, capsys: Any) -> None:
    path = tmp_path / "run.arrow"
    _record("puma.yaml", path)
    r = run_replay(str(path), from_s=0.2, to_s=0.4)["replay"]
    assert r["identical"] and r["cycles_compared"] == 201
    assert main(["replay", str(path), "--quiet"]) == 0
    assert main(["replay", str(path), "--quiet", "--set", "td.gains.kv=10", "--fail-on-difference"]) == 1
    assert "differs from the recording" in capsys.readouterr().out


def test_bad_recordings_are_refused_with_what_is_wrong(tmp_path: Path, capsys: Any) -> None:
    path = tmp_path / "run.arrow"
    _record("puma.yaml", path, duration=0.2)
    data = path.read_bytes()
    cut = tmp_path / "cut.arrow"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="truncated or corrupted"):
        read_recording(cut)
    other = tmp_path / "other.arrow"
    other.write_bytes(b"this is not an arrow file at all" * 10)
    assert main(["replay", str(other)]) == 2
    err = capsys.readouterr().err
    assert "not a readable recording" in err and "Traceback" not in err
    assert main(["replay", str(tmp_path / "missing.arrow")]) == 2
    assert main(["replay", str(path), "--config", str(ROOT / "configs" / "panda_shared.yaml")]) == 2
    assert "a recording of robot puma560" in capsys.readouterr().err


def test_a_recording_from_a_newer_format_is_refused(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.ipc as ipc

    path = tmp_path / "run.arrow"
    _record("puma.yaml", path, duration=0.1)
    with pa.memory_map(str(path)) as src:
        table = ipc.open_file(src).read_all()
    meta = dict(table.schema.metadata)
    meta[b"version"] = b"99"
    newer = tmp_path / "newer.arrow"
    with pa.OSFile(str(newer), "wb") as sink, ipc.new_file(sink, table.schema.with_metadata(meta)) as w:
        w.write_table(table.replace_schema_metadata(meta))
    with pytest.raises(RecordingError, match="version 99 is newer"):
        read_recording(newer)


def test_the_recording_holds_the_sensor_record_itself(tmp_path: Path) -> None:
    """Raw encoder counts (whole numbers), gauges and sensor ids, as SP read them."""
    path = tmp_path / "run.arrow"
    _record("puma.yaml", path, duration=0.2)
    rec = read_recording(path)
    s = rec.streams["sensors"]
    assert rec.present["sensors"].all() and rec.ticks[0] == -1
    np.testing.assert_array_equal(s["counts"], np.rint(s["counts"]))
    assert np.abs(s["gauges"]).max() > 0 and (s["sensor_ids"] > 0).all()
    assert rec.config["start_q"] is not None and rec.meta["format"] == "nasrem-recording"


def test_the_viewer_shows_the_recording_beside_the_replay(tmp_path: Path) -> None:
    from test_viewer import read_rows

    from nasrem.viewer import blueprint as bp
    from nasrem.viewer.rerun_mode import parse_rerun_option

    path = tmp_path / "run.arrow"
    recorded = _record("puma.yaml", path, duration=0.3)
    out = tmp_path / "replay.rrd"
    replayed = run_replay(str(path), rerun=parse_rerun_option(f"save:{out}"))
    assert replayed["replay"]["identical"]
    rows, _, _, _ = read_rows(out)
    for i in range(6):
        for plot in ("position", "velocity", "error", "torque"):
            assert rows[f"/{bp.joint(i)}/{plot}/recorded"] == recorded["servo_cycles"]
        assert rows[f"/{bp.joint(i)}/torque"] == replayed["servo_cycles"]


def test_a_nasrem_set_during_the_run_is_replayed_at_its_tick(tmp_path: Path) -> None:
    """A request the executor applied at some tick of the recorded run (sent while it ran, at whatever
    tick it arrived) is sent again by the replay so that it is applied at that same tick: bit for bit."""
    from nasrem.gds.global_data_system import GlobalDataSystem
    from nasrem.requests import send_request

    sent: list[int] = []

    def send_once(sup: Any, mon: Any, health: Any) -> None:
        if not sent and mon.last_tick > 200:
            cli = GlobalDataSystem.attach(sup.gds.name, sup.gds.layout, "l2")
            sent.append(send_request(cli, "td.servo_algorithm", "pd_gravity"))
            cli.close()

    cfg = load_config(ROOT / "configs" / "puma.yaml", ["goals.max_joint_error_rad=0.02"])  # (pd_gravity's friction sag)
    cfg["clock"] = "lockstep"
    path = tmp_path / "run.arrow"
    recorded = run(cfg, 1.0, quiet=True, record=path, on_poll=send_once)
    plain = run(cfg, 1.0, quiet=True)
    assert sent and recorded["servo_digest"] != plain["servo_digest"]  # the switch changed the run
    rec = read_recording(path)
    ((tick, reqs),) = rec.requests.items()
    assert tick > 200  # applied when it arrived, mid-run
    assert reqs[0]["key"] == "td.servo_algorithm" and reqs[0]["owner"] == "td" and reqs[0]["status"] == 0
    r = run_replay(str(path))["replay"]
    assert r["identical"], r["first_difference"]


@pytest.mark.parametrize("device", ["keyboard", "remote"])
def test_a_keyboard_teleoperation_run_replays_input_by_input(tmp_path: Path, device: str) -> None:
    """Key presses written on op.device while a lockstep run goes on (the supervisor's polls land them at
    ticks nobody chose): the operator logs each value it took with its tick, the recording keeps them,
    and the replay publishes them again for the same ticks, so the run replays bit for bit. A remote
    device's values are the bridge's (op.device's writer with operator.input: remote), its last one a hold."""
    from nasrem.gds.global_data_system import GlobalDataSystem
    from nasrem.gds.status import Status

    presses: list[int] = []

    def press(sup: Any, mon: Any, health: Any) -> None:
        if len(presses) < 3 and mon.last_tick > 200 * (len(presses) + 1):
            dev = GlobalDataSystem.attach(sup.gds.name, sup.gds.layout, sup.gds.layout.record("op.device").writer)
            w = dev.writer("op.device")
            w.value["seq"], w.value["engaged"] = len(presses) + 1, not (device == "remote" and len(presses) == 2)
            w.value["offset"][:] = 0.0
            w.value["offset"][len(presses)] = 0.01
            w.publish(len(presses) + 1, Status.OK)
            dev.close()
            presses.append(mon.last_tick)

    cfg = load_config(ROOT / "configs" / "puma_teleop.yaml", [f"operator.input={device}"])
    cfg["clock"] = "lockstep"
    path = tmp_path / "teleop.arrow"
    recorded = run(cfg, 1.5, quiet=True, record=path, on_poll=press)
    assert len(presses) == 3 and recorded["recording"]["lossless"], recorded["recording"]
    rec = read_recording(path)
    taken = [e for events in rec.inputs.values() for e in events]
    assert [e["record"] for e in taken] == ["op.device"] * 3
    plain = run(cfg, 1.5, quiet=True)
    assert recorded["servo_digest"] != plain["servo_digest"]  # the presses moved the arm
    r = run_replay(str(path))["replay"]
    assert r["identical"], r["first_difference"]


def test_a_level_2_commanded_run_replays_command_by_command(tmp_path: Path) -> None:
    """A client's move on the idle PUMA mid-run: the executor logs the command it took with its tick,
    and the replay (no Level-2 process in it) publishes it again for that tick: bit for bit."""
    from nasrem.client.local import Arm

    clients: list[Arm] = []

    def command(sup: Any, mon: Any, health: Any) -> None:
        if not clients and mon.last_tick > 300:
            arm = Arm(sup.gds.name, name="replay-test")
            arm.move_joints(arm.state().q + 0.1, duration=0.5)
            clients.append(arm)

    cfg = load_config(ROOT / "configs" / "puma_idle.yaml")
    cfg["clock"] = "lockstep"
    path = tmp_path / "commanded.arrow"
    try:
        recorded = run(cfg, 2.0, quiet=True, record=path, on_poll=command)
    finally:
        for arm in clients:
            arm.close()
    rec = read_recording(path)
    taken = [e["record"] for events in rec.inputs.values() for e in events]
    assert taken == ["l2.command"], taken
    plain = run(cfg, 2.0, quiet=True)
    assert recorded["servo_digest"] != plain["servo_digest"]  # the command moved the arm
    r = run_replay(str(path))["replay"]
    assert r["identical"], r["first_difference"]


@pytest.fixture(scope="module")
def realtime_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """One second of configs/puma.yaml in real time, recorded."""
    cfg = load_config(ROOT / "configs" / "puma.yaml", ["servo.startup_budget=off"])
    path = tmp_path_factory.mktemp("rt") / "rt.arrow"
    recorded = run(cfg, 1.0, quiet=True, record=path)
    assert recorded["exit_code"] == 0 and recorded["recording"]["lossless"]
    return path, recorded


def test_a_real_time_recording_replays_input_by_input(realtime_recording: tuple[Path, dict[str, Any]]) -> None:
    """Each node runs its recorded cycles fed the versions they consumed, and the executor its recorded
    readings of the clock: every field of every cycle comes out as recorded, bit for bit, whatever the
    host did then (late samples, stale terms, overload holds)."""
    path, recorded = realtime_recording
    r = run_replay(str(path))["replay"]
    assert r["fed"] == "as_consumed" and r["unmet_pins"] == 0
    assert r["cycles_compared"] == recorded["servo_cycles"] and not any(r["missing_samples"].values())
    assert r["identical"], r["first_difference"]
    # a changed gain differs, and says by how much
    changed = run_replay(str(path), sets=["td.gains.kp=100"])["replay"]
    assert changed["fed"] == "as_consumed" and not changed["identical"]
    assert max(changed["max_abs_torque_difference_nm"]) > 0


def test_a_real_time_recording_replayed_in_lockstep_has_its_first_difference_attributed(
    realtime_recording: tuple[Path, dict[str, Any]],
) -> None:
    """The lockstep replay (no timing is asserted: whatever the host does, the report says why the
    lockstep replay differs where it first does in a deciding field, and the timing fields are set apart)."""
    path, _ = realtime_recording
    summary = path.with_name("lockstep.json")
    assert main(["replay", str(path), "--lockstep", "--quiet", "--summary", str(summary)]) == 0
    r = json.loads(summary.read_text())["replay"]
    assert r["fed"] == "lockstep" and r["recorded_clock"] == "realtime" and r["cycles_compared"] > 0
    assert not r["identical"]  # command_age_ns is wall-clock time in the recording, lockstep in the replay
    assert "command_age_ns" in r["differing_cycles"]["servo"]
    if not r["identical_decisions"]:
        a = r["attribution"]
        assert a["cycle"] == r["first_differing_decision"]["cycle"]
        assert a["cause"].startswith(("late sample", "stale term", "unexplained")) or a["consumed_before"], a
        if a["consumed_before"]:  # a node that computed a sample from another input version names them
            d = a["consumed_before"]
            assert d["sample"] <= a["cycle"] and d["recorded_tick"] != d["replayed_tick"]
            assert d["cause"].startswith(f"{d['node']} computed sample {d['sample']} from {d['input']} of tick")
    # The executor computed each command from the state it consumed, and SP each state from the arm's
    # sample it consumed: the consumption log agrees with the histories, row by row, in real time.
    # (a row is a tick: the executor's cycle of tick t is consumed row t; its command for sample s is
    # servo row s, which names t)
    rec = read_recording(path)
    ex, servo, t0 = rec.streams["consumed.executor"], rec.streams["servo"], int(rec.ticks[0])
    rows = np.flatnonzero(rec.present["servo"])
    assert len(rows) > 500
    cycle_rows = servo["tick"][rows] - t0
    rows, cycle_rows = rows[cycle_rows < rec.rows], cycle_rows[cycle_rows < rec.rows]  # (past the last row)
    assert rec.present["consumed.executor"][cycle_rows].all()
    assert np.array_equal(ex["sp.joint_state.tick"][cycle_rows], servo["src_tick"][rows])
    sp = rec.streams["consumed.sp"]
    took = set(sp["hw.sensors.tick"][rec.present["consumed.sp"]].tolist())
    assert set(rec.streams["sp"]["tick"][rec.present["sp"]].tolist()) <= took
    assert r["consumed"] is not None and r["consumed"]["cycles_compared"] > 0


def test_step_runs_to_from_then_a_cycle_per_line(tmp_path: Path) -> None:
    import io

    path = tmp_path / "run.arrow"
    _record("puma.yaml", path, duration=0.3)
    r = run_replay(str(path), from_s=0.1, step=io.StringIO("\n\n5\nc\n"))["replay"]
    assert r["identical"] and r["cycles_compared"] == 201


def test_samples_the_recording_has_no_row_for_are_counted_not_compared() -> None:
    """A chunk of replayed samples none of which the recording has (a real-time run skipped them)."""
    from nasrem.interfaces.recording import Recording
    from nasrem.interfaces.records import record_dtypes
    from nasrem.replay.compare import ReplayComparison

    dts = record_dtypes(6)
    rows = 5
    streams = {
        s: np.zeros(rows, dtype=dts[ring])
        for s, ring in (("sensors", "hist.sensors"), ("hw", "hist.hw"), ("sp", "hist.sp"), ("servo", "hist.servo"))
    }
    present = {s: np.zeros(rows, dtype=bool) for s in streams}
    rec = Recording("x", {"rate_hz": "1000"}, {}, np.arange(-1, rows - 1), streams, present, {}, {})
    cmp = ReplayComparison(rec)
    got = np.zeros(3, dtype=dts["hist.servo"])
    got["src_tick"] = [0, 1, 2]
    cmp._compare("servo", got)
    assert cmp.missing["servo"] == 3 and cmp.compared == 0 and not cmp.summary()["identical"]


def test_a_field_an_earlier_recording_lacks_is_named_not_a_traceback() -> None:
    """A recording made before hist.servo had state_age_ns: the other fields are compared, the missing
    one is named, and the replay does not call itself identical."""
    from nasrem.interfaces.recording import Recording
    from nasrem.interfaces.records import record_dtypes
    from nasrem.replay.compare import ReplayComparison

    dts = record_dtypes(6)
    servo = dts["hist.servo"]
    older = np.dtype([(n, servo.fields[n][0]) for n in servo.names if n != "state_age_ns"])
    rows = 4
    streams = {
        "sensors": np.zeros(rows, dtype=dts["hist.sensors"]),
        "hw": np.zeros(rows, dtype=dts["hist.hw"]),
        "sp": np.zeros(rows, dtype=dts["hist.sp"]),
        "servo": np.zeros(rows, dtype=older),
    }
    streams["servo"]["src_tick"] = np.arange(-1, rows - 1)
    present = {s: np.ones(rows, dtype=bool) for s in streams}
    rec = Recording("x", {"rate_hz": "1000"}, {}, np.arange(-1, rows - 1), streams, present, {}, {})
    cmp = ReplayComparison(rec)
    got = np.zeros(3, dtype=servo)
    got["src_tick"] = [0, 1, 2]
    got["state_age_ns"] = 12345
    cmp._compare("servo", got)
    s = cmp.summary()
    assert cmp.compared == 3 and s["first_difference"] is None
    assert s["fields_not_recorded"] == {"servo": ["state_age_ns"]} and not s["identical"]
