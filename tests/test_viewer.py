"""The Rerun view: ``--rerun`` parsing, and the viewer node logging every servo cycle of a real segment.

The node tests create a real global data system segment (unique run id), append synthetic samples to
the history rings as the arm, SP and executor processes would, drive :class:`ViewerNode` through
``configure`` / ``cycle`` / ``shutdown`` in this process, and read the .rrd back with Rerun's own
reader (``rerun.chunk.RrdReader``). The end-to-end test (slow) runs the node set in lockstep with the
viewer saving a recording and checks it against the run summary.
"""

from __future__ import annotations

import contextlib
import inspect
import os
import uuid
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from nasrem.config import load_config
from nasrem.errors import ConfigError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.layout import Layout
from nasrem.interfaces.records import HISTORY_CAPACITY
from nasrem.interfaces.vocabulary import DRIVE_BRAKING, DRIVE_ON, SUPPORT_DYNAMICS, SUPPORT_KINEMATICS, HoldReason, Mode
from nasrem.nodeset import build_node_layout
from nasrem.runtime.control import supervisor_record_spec
from nasrem.runtime.node import NodeContext
from nasrem.runtime.stats import CycleStats, NodeState, stats_record_name, stats_record_spec
from nasrem.viewer import RerunMode, default_rerun_mode, parse_rerun_option
from nasrem.viewer import blueprint as bp
from nasrem.viewer.viewer_node import ViewerNode, viewer_node_spec, viewer_settings

ROOT = Path(__file__).resolve().parents[1]
PERIOD_NS = 1_000_000
NODES = ["viewer", "arm", "sp", "executor"]
HEADLESS: dict[str, str] = {}
DISPLAY = {"DISPLAY": ":0"}


# -- --rerun ---------------------------------------------------------------------------------------
def test_parse_rerun_option_forms() -> None:
    assert parse_rerun_option("off") == RerunMode("off")
    assert parse_rerun_option("save") == RerunMode("save")
    assert parse_rerun_option("save:out/demo.rrd").path == "out/demo.rrd"
    assert parse_rerun_option("serve") == RerunMode("serve")
    assert parse_rerun_option("serve:8080") == RerunMode("serve", web_port=8080)
    assert parse_rerun_option("serve:8080:9000") == RerunMode("serve", web_port=8080, grpc_port=9000)
    assert parse_rerun_option("spawn", DISPLAY) == RerunMode("spawn")
    assert parse_rerun_option(" SAVE ").kind == "save"


def test_default_mode_saves_under_runs_when_headless() -> None:
    mode = parse_rerun_option(None, HEADLESS)
    assert mode.kind == "save" and mode.implicit and mode.enabled
    assert mode.recording_path("abc") == Path("runs/abc.rrd")
    assert "rerun runs/abc.rrd" in mode.describe("abc")
    assert default_rerun_mode(DISPLAY).kind == "spawn"
    assert parse_rerun_option("auto", {"WAYLAND_DISPLAY": "wayland-0"}).kind == "spawn"


def test_save_into_a_directory(tmp_path: Path) -> None:
    assert parse_rerun_option(f"save:{tmp_path}").recording_path("r1") == tmp_path / "r1.rrd"
    assert parse_rerun_option("save:some/dir/").recording_path("r1") == Path("some/dir/r1.rrd")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("bogus", "is not one of"),
        ("save:", "needs a path"),
        ("save:out.txt", "must end in .rrd"),
        ("serve:web", "not a number"),
        ("serve:0", "not a port number"),
        ("serve:9090:9090", "must differ"),
        ("serve:1:2:3", "expected serve"),
        ("spawn", "needs a display"),
        ("off:x", "is not one of"),
    ],
)
def test_parse_rerun_option_errors_name_the_option(text: str, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_rerun_option(text, HEADLESS)
    assert "--rerun" in str(err.value) and needle in str(err.value)


def test_web_url_points_the_web_viewer_at_the_grpc_server() -> None:
    mode = RerunMode("serve", web_port=9191, grpc_port=9877)
    assert mode.web_url() == "http://localhost:9191/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9877%2Fproxy"
    assert mode.recording_path("x") is None


def test_viewer_settings_are_validated() -> None:
    assert viewer_settings({"period_s": 0.05}).period_s == 0.05
    with pytest.raises(ConfigError, match=r"viewer\.period"):
        viewer_settings({"period": 0.05})
    with pytest.raises(ConfigError, match=r"viewer\.rate_3d_hz.*out of range"):
        viewer_settings({"rate_3d_hz": 0})
    with pytest.raises(ConfigError, match="expected a number"):
        viewer_settings({"nice": "low"})
    cfg = load_config(ROOT / "configs" / "puma.yaml", ["viewer.period_s=0.5"])  # the run config's section
    assert viewer_node_spec(cfg, RerunMode("save"), PERIOD_NS).config.viewer.period_s == 0.5


def test_viewer_node_spec_is_slow_and_outside_the_chain() -> None:
    cfg = load_config(ROOT / "configs" / "puma.yaml")
    spec = viewer_node_spec(cfg, RerunMode("save"), PERIOD_NS)
    assert spec.schedule.period_ns == 100 * PERIOD_NS
    assert not spec.schedule.inputs and not spec.schedule.wake_on
    assert spec.rt.priority is None and spec.rt.gc == "default"
    with pytest.raises(ConfigError):
        viewer_node_spec(cfg, RerunMode("off"), PERIOD_NS)


# -- the node on a real segment --------------------------------------------------------------------
def read_rows(path: Path) -> tuple[Counter[str], set[str], dict[str, list[str]], list[Any]]:
    """Temporal rows per entity, the static entities, timelines per entity, and the recording entries."""
    reader = RrdReader(path)
    rows: Counter[str] = Counter()
    static: set[str] = set()
    timelines: dict[str, list[str]] = {}
    for chunk in reader.store().stream():
        if chunk.is_static:
            static.add(chunk.entity_path)
        else:
            rows[chunk.entity_path] += chunk.num_rows
            timelines[chunk.entity_path] = sorted(chunk.timeline_names)
    return rows, static, timelines, reader.recordings()


def event_texts(path: Path) -> list[str]:
    texts: list[str] = []
    for chunk in RrdReader(path).store().stream():
        if chunk.entity_path == "/events" and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = next(c for c in batch.schema.names if c.endswith("TextLog:text"))
            for row in batch.column(col).to_pylist():
                texts.extend(row)
    return texts


@dataclass
class FakeClock:
    """What a node may ask its clock (``nasrem.runtime.node.Clock``), driven by the test."""

    kind: str
    period_ns: int
    base_period_ns: int = PERIOD_NS
    end_tick: int | None = None
    t: int = 0

    def now_ns(self) -> int:
        return self.t


class Plant:
    """Writes synthetic ``hist.hw`` / ``hist.sp`` / ``hist.servo`` samples and stats as the nodes would."""

    def __init__(self, layout: Layout, name: str) -> None:
        self.handles = {p: GlobalDataSystem.attach(name, layout, p) for p in ("arm", "sp", "executor")}
        self.hw = self.handles["arm"].ring_writer("hist.hw")
        self.sp = self.handles["sp"].ring_writer("hist.sp")
        self.servo = self.handles["executor"].ring_writer("hist.servo")
        self.s_hw, self.s_sp, self.s_servo = self.hw.new_sample(), self.sp.new_sample(), self.servo.new_sample()
        self.stats = {p: CycleStats(self.handles[p].writer(stats_record_name(p))) for p in ("arm", "sp", "executor")}
        for st in self.stats.values():
            st.set_state(NodeState.RUNNING)
            st.publish(-1)
        self.tick = 0
        self.mono0 = 1_000_000_000_000

    def step(self, n: int, mode: int = Mode.RUNNING, reason: int = HoldReason.NONE) -> None:
        for _ in range(n):
            k = self.tick
            q = 0.3 * np.sin(0.01 * k + np.arange(6))
            h = self.s_hw
            h["tick"], h["sim_time_ns"], h["t_sample_ns"] = k, k * PERIOD_NS, self.mono0 + k * PERIOD_NS
            h["q_true"], h["qd_true"], h["qd_meas"] = q, 0.01 * q, 0.01 * q + 1e-3
            h["tau_applied"], h["tau_meas"] = 2 * q, 2 * q + 0.01
            h["latency_ns"] = 150_000 if k % 2 else -1
            h["saturated"] = 1 if 300 <= k < 305 else 0
            h["drive_state"] = DRIVE_BRAKING if 610 <= k < 640 else DRIVE_ON
            self.hw.append(h)
            s = self.s_sp
            s["tick"], s["q_raw"], s["q"], s["qd"] = k, q + 1e-4, q, 0.01 * q
            s["valid"] = 1
            if 400 <= k < 403 or k == 420:  # joint 3 rejected twice within one event interval
                s["valid"][2] = 0
            s["wrench"] = [1.0, 0.0, -9.81, 0.0, 0.1, 0.0]
            s["wrist_valid"] = 0 if 600 <= k < 606 else 1
            self.sp.append(s)
            v = self.s_servo
            v["tick"], v["src_tick"], v["q_d"], v["qd_d"], v["q"], v["qd"] = k, k, q + 1e-3, 0.01 * q, q, 0.01 * q
            v["tau"], v["tau_demand"] = 2 * q, 2 * q
            v["mode"], v["hold_reason"] = mode, reason
            v["x"], v["x_d"] = [0.4, 0.1 * np.sin(0.01 * k), 0.5], np.nan
            v["e_x"] = 0.0
            v["dynamics_age_ticks"], v["kinematics_age_ticks"] = k % 12, 0
            v["manipulability"], v["damping"] = 0.05, 0.0
            self.servo.append(v)
            for st in self.stats.values():
                st.record_cycle(20_000, 100_000, 0, False)
                st.publish(k)
            self.tick += 1

    def close(self) -> None:
        for g in self.handles.values():
            g.close()


@pytest.fixture
def segment() -> Iterator[tuple[GlobalDataSystem, Layout]]:
    cfg = load_config(ROOT / "configs" / "puma.yaml")
    layout = build_node_layout(cfg, [stats_record_spec(n) for n in NODES] + [supervisor_record_spec(NODES)])
    gds = GlobalDataSystem.create(layout, run_id=f"test_viewer_{os.getpid()}_{uuid.uuid4().hex[:8]}")
    try:
        yield gds, layout
    finally:
        gds.close()


def make_viewer(
    gds: GlobalDataSystem, layout: Layout, out: Path, kind: str = "realtime", restarts: int = 0
) -> tuple[ViewerNode, FakeClock, GlobalDataSystem]:
    cfg = load_config(ROOT / "configs" / "puma.yaml")
    # (configured in the test's own process: neither renice it nor put it under SCHED_IDLE)
    settings = {"nice": 0, "idle_policy": False, "pace_timeout_s": 0.0}
    spec = viewer_node_spec(cfg, parse_rerun_option(f"save:{out}"), PERIOD_NS, settings)
    handle = GlobalDataSystem.attach(gds.name, layout, "viewer")
    clock = FakeClock(kind, spec.schedule.period_ns)
    ctx = NodeContext("viewer", handle, spec.config, spec.schedule, clock, restarts, ports=spec.ports)
    node = ViewerNode()
    node.configure(ctx)
    return node, clock, handle


def test_every_servo_cycle_is_logged_on_three_timelines(
    segment: tuple[GlobalDataSystem, Layout], tmp_path: Path
) -> None:
    gds, layout = segment
    out = tmp_path / "view.rrd"
    plant = Plant(layout, gds.name)
    node, _, handle = make_viewer(gds, layout, out)
    try:
        total = 0
        for k, n in enumerate((37, 100, 0, 263, 250)):  # uneven blocks, one empty
            plant.step(n, mode=Mode.HOLD if k == 3 else Mode.RUNNING, reason=HoldReason.STALE_DYNAMICS if k == 3 else 0)
            total += n
            node.cycle(k * 100, k * 100 * PERIOD_NS)
        node.shutdown()
    finally:
        plant.close()
        handle.close()
    rows, static, timelines, recordings = read_rows(out)
    assert [r.recording_id for r in recordings] == [gds.run_id]
    assert recordings[0].application_id == "nasrem"
    for i in range(6):
        for leaf in ("position", "velocity", "error", "torque"):
            assert rows[f"/{bp.joint(i)}/{leaf}"] == total, (i, leaf)
        assert rows[f"/{bp.sensor(i)}/position"] == total
        assert rows[f"/{bp.sensor(i)}/velocity"] == rows[f"/{bp.sensor(i)}/torque"] == total
    assert timelines["/joints/j1/position"] == ["servo_cycle", "sim_time", "wall_time"]
    for path in (bp.WM_AGE, bp.WM_MANIP, bp.WM_DAMPING, bp.WRIST_FORCE):
        assert rows[f"/{path}"] == total, path
    assert rows[f"/{bp.RT_LATENCY}"] == total // 2  # only the cycles with a new command carry a latency
    # 3D, decimated: 25 Hz arm, 100 Hz tool path.
    assert rows[f"/{bp.ARM_LINKS}"] == len(range(0, total, 40))
    assert rows[f"/{bp.PATH_ACTUAL}"] == rows[f"/{bp.PATH_DESIRED}"] == len(range(0, total, 10))
    assert rows[f"/{bp.WRENCH_FORCE}"] == rows[f"/{bp.TOOL}"] == rows[f"/{bp.ARM_LINKS}"]
    assert rows[f"/{bp.RT_LATENESS}"] >= 3 and rows[f"/{bp.RT_MISSES}"] >= 3
    assert rows[f"/{bp.SERVO_MODE}"] == 3  # RUNNING, HOLD, RUNNING
    assert {f"/{bp.BASE}", f"/{bp.CZ_FRAME}", "/joints/j1/position"} <= static
    texts = event_texts(out)
    assert any("servo HOLD (stale_dynamics)" in t for t in texts)
    assert any("servo resumed" in t for t in texts)
    assert any("saturated" in t for t in texts)
    assert sum("SP rejected the joint 3 reading" in t for t in texts) == 1  # one per interval; at a block's start
    assert sum("wrist sensor reading invalid" in t for t in texts) == 1
    assert sum("arm braking" in t for t in texts) == 1
    assert not any("joint 1 reading" in t for t in texts)
    assert any(f"{total} servo cycles recorded" in t for t in texts)
    assert len(RrdReader(out).blueprints()) == 1


def test_records_become_events_and_states(segment: tuple[GlobalDataSystem, Layout], tmp_path: Path) -> None:
    gds, layout = segment
    out = tmp_path / "events.rrd"
    plant = Plant(layout, gds.name)
    coord = GlobalDataSystem.attach(gds.name, layout, "coordinator")
    node, _, handle = make_viewer(gds, layout, out)
    try:
        act = coord.writer("wm.activation")
        act.value["active"] = SUPPORT_KINEMATICS | SUPPORT_DYNAMICS
        act.value["healthy"] = SUPPORT_KINEMATICS
        act.publish(0)
        plant.step(50)
        node.cycle(0, 0)
        st = plant.stats["sp"]
        st.set("restarts", 1)
        st.set_error("ValueError: injected")
        st.set_state(NodeState.FAILED)
        st.publish(49)
        act.value["healthy"] = SUPPORT_KINEMATICS | SUPPORT_DYNAMICS
        act.publish(49)
        plant.step(50)
        node.cycle(100, 0)
        node.shutdown()
    finally:
        plant.close()
        coord.close()
        handle.close()
    rows, _, _, _ = read_rows(out)
    assert rows["/state/supports/dynamics"] == 2  # "active, stale" then "active"
    assert rows["/state/supports/kinematics"] == 1
    texts = event_texts(out)
    assert any("node sp FAILED: ValueError: injected" in t for t in texts)
    assert any("node sp restarted" in t for t in texts)
    assert any("dynamics: active, stale" in t for t in texts)


def test_a_lapped_viewer_says_how_many_samples_it_lost(
    segment: tuple[GlobalDataSystem, Layout], tmp_path: Path
) -> None:
    gds, layout = segment
    out = tmp_path / "lost.rrd"
    arm = GlobalDataSystem.attach(gds.name, layout, "arm")
    node, _, handle = make_viewer(gds, layout, out)
    try:
        w = arm.ring_writer("hist.hw")
        s = w.new_sample()
        extra = 1000
        for k in range(HISTORY_CAPACITY + extra):
            s["tick"] = k
            s["latency_ns"] = -1
            w.append(s)
        node.cycle(0, 0)
        assert node.recorder.lost["hist.hw"] == extra
        assert node.recorder.rows["hist.hw"] == HISTORY_CAPACITY
        node.shutdown()
    finally:
        arm.close()
        handle.close()
    assert any(f"viewer lost {extra} samples of hist.hw" in t for t in event_texts(out))


def test_lockstep_viewer_waits_for_the_chain_at_the_end(
    segment: tuple[GlobalDataSystem, Layout], tmp_path: Path
) -> None:
    gds, layout = segment
    out = tmp_path / "lockstep.rrd"
    plant = Plant(layout, gds.name)
    node, clock, handle = make_viewer(gds, layout, out, kind="lockstep")
    try:
        plant.step(120)
        node.cycle(100, 100 * PERIOD_NS)
        clock.end_tick = 150
        plant.step(30)  # the chain's last ticks arrive after the viewer's last cycle
        node.shutdown()
    finally:
        plant.close()
        handle.close()
    rows, _, _, _ = read_rows(out)
    assert rows["/joints/j1/position"] == 150


def test_a_restarted_viewer_writes_a_second_file(segment: tuple[GlobalDataSystem, Layout], tmp_path: Path) -> None:
    gds, layout = segment
    out = tmp_path / "first.rrd"
    plant = Plant(layout, gds.name)
    node, _, handle = make_viewer(gds, layout, out, restarts=1)
    try:
        plant.step(10)
        node.cycle(0, 0)
        node.shutdown()
    finally:
        plant.close()
        handle.close()
    assert not out.exists()
    rows, _, _, _ = read_rows(tmp_path / "first.restart1.rrd")
    assert rows["/joints/j1/position"] == 10


# -- end to end ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_lockstep_run_recording_matches_the_summary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import nasrem.run as run_module
    from nasrem.nodeset import build_node_specs, servo_period_ns

    # The lockstep viewer waits for the chain at most viewer.pace_timeout_s per cycle and final_wait_s at
    # the end (wall time: a slower host could end the recording before the run). With a cycle every 10
    # ticks and the longest pace, its last cycle is within 10 ticks of the end unless the chain runs
    # slower than 12 ticks/s (it runs ~1000), so the recording has every cycle on any host.
    cfg = load_config(ROOT / "configs" / "puma.yaml", ["viewer.period_s=0.01", "viewer.pace_timeout_s=0.8"])
    cfg["clock"] = "lockstep"
    out = tmp_path / "run.rrd"
    mode = parse_rerun_option(f"save:{out}")
    if "rerun" in inspect.signature(run_module.run).parameters:
        summary = run_module.run(cfg, 0.6, quiet=True, rerun=mode)
    else:  # until `nasrem run --rerun` lands: add the viewer node the way run() will
        monkeypatch.setattr(
            run_module,
            "build_node_specs",
            lambda c: [viewer_node_spec(c, mode, servo_period_ns(c)), *build_node_specs(c)],
        )
        summary = run_module.run(cfg, 0.6, quiet=True)
    assert summary["exit_code"] == 0, summary["stop_reason"]
    rows, static, timelines, recordings = read_rows(out)
    cycles = summary["servo_cycles"]
    assert cycles > 500
    for i in range(6):
        assert rows[f"/{bp.joint(i)}/position"] == cycles
        assert rows[f"/{bp.sensor(i)}/torque"] == summary["arm_samples"]
    assert timelines[f"/{bp.joint(0)}/position"] == ["servo_cycle", "sim_time", "wall_time"]
    for path in (bp.ARM_LINKS, bp.TOOL, bp.PATH_ACTUAL, bp.PATH_DESIRED, bp.WRENCH_FORCE, bp.WM_AGE, bp.WM_MANIP,
                 bp.WM_DAMPING, bp.RT_LATENESS, bp.RT_COMPUTE, bp.RT_MISSES, bp.SERVO_MODE, bp.EVENTS):  # fmt: skip
        assert rows[f"/{path}"] > 0, path
    assert any(p.startswith("/state/supports/") for p in rows)
    assert f"/{bp.BASE}" in static
    assert summary["nodes"]["viewer"]["state"] == "DONE"
    assert recordings[0].recording_id != "" and recordings[0].application_id == "nasrem"


def test_a_force_run_records_its_table_and_its_forces(tmp_path: Path) -> None:
    """puma_force: the table is in the scene; the force along the task's direction (set point, the world
    model's wrench) every servo cycle and MuJoCo's contact force every arm sample, with the phase."""
    import nasrem.run as run_module

    cfg = load_config(ROOT / "configs" / "puma_force.yaml", ["viewer.period_s=0.01", "viewer.pace_timeout_s=0.8"])
    cfg["clock"] = "lockstep"
    out = tmp_path / "force.rrd"
    summary = run_module.run(cfg, 0.4, quiet=True, rerun=parse_rerun_option(f"save:{out}"))
    assert summary["exit_code"] == 0, summary["stop_reason"]
    rows, static, _, _ = read_rows(out)
    assert f"/{bp.ENVIRONMENT}/table" in static
    assert rows[f"/{bp.FORCE_ALONG}"] == summary["servo_cycles"]
    assert rows[f"/{bp.FORCE_PHASE}"] == summary["servo_cycles"]
    assert rows[f"/{bp.FORCE_TRUE}"] == summary["arm_samples"]


# -- sinks -----------------------------------------------------------------------------------------
def test_each_run_gets_its_own_recording_id(tmp_path: Path) -> None:
    """Two runs from one long-lived process (a benchmark) must not merge into one recording."""
    from nasrem.viewer import open_recording_stream

    ids = []
    for run_id in ("run_a", "run_b"):
        rec, message = open_recording_stream(parse_rerun_option(f"save:{tmp_path}/"), run_id)
        rec.send_columns("x", [rr.TimeColumn("servo_cycle", sequence=[0])], rr.Scalars.columns(scalars=[1.0]))
        rec.flush()
        rec.disconnect()
        assert str(tmp_path / f"{run_id}.rrd") in message
        ids.append([r.recording_id for r in RrdReader(tmp_path / f"{run_id}.rrd").recordings()])
    assert ids == [["run_a"], ["run_b"]]


def test_serve_starts_the_web_viewer_on_localhost() -> None:
    import socket
    import urllib.request

    from nasrem.viewer import open_recording_stream

    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    mode = RerunMode("serve", web_port=ports[0], grpc_port=ports[1])
    rec, message = open_recording_stream(mode, f"serve_{uuid.uuid4().hex[:6]}")
    try:
        assert mode.web_url() in message
        with urllib.request.urlopen(f"http://127.0.0.1:{ports[0]}/", timeout=120) as r:  # liveness only
            assert r.status == 200 and b"rerun" in r.read().lower()
    finally:
        rec.disconnect()


def test_the_default_recordings_folder_keeps_the_newest_and_clean_runs_empties_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from nasrem.cli import main
    from nasrem.viewer.rerun_mode import prune_recordings, recordings

    monkeypatch.chdir(tmp_path)
    runs = tmp_path / "runs"
    runs.mkdir()
    for k in range(5):
        f = runs / f"r{k}.rrd"
        f.write_bytes(b"x" * 10)
        os.utime(f, (1000 + k, 1000 + k))  # r0 the oldest
    (runs / "notes.txt").write_text("not a recording")
    assert [f.name for f in prune_recordings(3)] == ["r0.rrd", "r1.rrd"]
    assert [f.name for f in recordings()] == ["r2.rrd", "r3.rrd", "r4.rrd"]
    assert main(["clean", "--runs", "--dry-run"]) == 0
    assert len(recordings()) == 3 and "would remove 3 recording(s)" in capsys.readouterr().out
    assert main(["clean", "--runs"]) == 0
    assert recordings() == [] and (runs / "notes.txt").exists()


@pytest.mark.slow
def test_in_real_time_the_viewer_runs_on_what_the_chain_leaves(tmp_path: Path) -> None:
    # SCHED_IDLE for the viewer process (and the Rerun threads it starts), the chain's stay SCHED_OTHER.
    from nasrem.run import run

    cfg = load_config(ROOT / "configs" / "puma.yaml", ["servo.startup_budget=false"])
    cfg["clock"] = "realtime"
    seen: dict[str, set[int]] = {}

    def policies(sup, mon, health) -> None:  # type: ignore[no-untyped-def]
        if mon.last_tick < 200:  # (the run under way, every process long configured)
            return
        for name in ("viewer", "executor"):
            pid = sup.pid_of(name)
            if pid:
                with contextlib.suppress(OSError):
                    seen.setdefault(name, set()).update(
                        os.sched_getscheduler(int(t)) for t in os.listdir(f"/proc/{pid}/task")
                    )

    s = run(cfg, 1.5, quiet=True, rerun=parse_rerun_option(f"save:{tmp_path}/"), on_poll=policies)
    assert s["exit_code"] == 0
    assert seen["viewer"] == {os.SCHED_IDLE}, "every thread of the viewer"
    assert seen["executor"] == {os.SCHED_OTHER}
