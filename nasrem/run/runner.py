"""``run``: start the node set of a configuration under its supervisor, watch it, and summarise it."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nasrem.bridge.process import BridgeProcess
from nasrem.config.sections import run_sections
from nasrem.description.robot_description import RobotDescription
from nasrem.errors import ConfigError
from nasrem.initial import initial_configuration
from nasrem.nodeset import build_node_layout, build_node_specs, servo_period_ns
from nasrem.run.monitor import RunMonitor
from nasrem.run.preflight import refuse_shared_cores, startup_budget
from nasrem.run.record import RunRecorder
from nasrem.run.robot_check import check_before_the_first_torque
from nasrem.run.status import StatusLine
from nasrem.run.stopping import ControlledStop
from nasrem.run.summary import build_summary
from nasrem.runtime import consumption
from nasrem.runtime.rt import CpuLatencyRequest
from nasrem.runtime.supervisor import Health, Supervisor
from nasrem.td.force_task import force_task_length_s
from nasrem.td.planner import make_trajectory
from nasrem.td.torque_gains import check_static_error
from nasrem.viewer.rerun_mode import RerunMode
from nasrem.wm.robot import Robot


def run_duration_s(cfg: dict[str, Any], duration: float | None) -> float:
    """The run length: ``--duration``, else the config's ``duration_s``, else the trajectory's length."""
    if duration is not None:
        return duration
    if cfg["duration_s"] is not None:
        return float(cfg["duration_s"])
    td = run_sections(cfg).td
    return make_trajectory(td.trajectory).duration_s + force_task_length_s(td)


def run(
    cfg: dict[str, Any],
    duration_s: float,
    status_interval_s: float = 1.0,
    quiet: bool = False,
    on_poll: Callable[[Supervisor, RunMonitor, Health], None] | None = None,
    on_end: Callable[[Supervisor, RunMonitor, dict[str, Any]], None] | None = None,
    rerun: RerunMode | None = None,
    record: str | Path | None = None,
    bridge: bool = False,
    log_consumption: bool = False,
) -> dict[str, Any]:
    """Run the node set of ``cfg`` for ``duration_s`` (0: until stopped) and return the summary.

    ``on_poll(supervisor, monitor, health)`` is called at every supervisor poll (about every 50 ms)
    after the monitor has read the rings: fault injection and extra measurements hook in here.
    ``on_end(supervisor, monitor, summary)`` may add to the summary before the segment is closed.
    ``rerun``: where the live view goes (:func:`nasrem.viewer.parse_rerun_option`); None or off: no viewer.
    ``record``: write the run's native recording there (:mod:`nasrem.run.record`, for ``nasrem replay``).
    ``bridge``: serve the run over Zenoh beside it (``cfg["bridge"]``, :mod:`nasrem.bridge`).
    ``log_consumption``: log which input versions each node consumed (:mod:`nasrem.runtime.consumption`;
    with ``record`` always).
    """
    log = (lambda m: None) if quiet else (lambda m: print(f"nasrem: {m}", file=sys.stderr))
    # The robot: what was defaulted or chosen for it, and its self-test before the first torque.
    desc = RobotDescription.load(cfg["robot"])
    for note in desc.notes:
        log(f"robot {desc.name}: {note}")
    check_before_the_first_torque(cfg, desc)
    robot = Robot.from_description(desc)
    sections = run_sections(cfg)
    check_static_error(robot, sections.td, sections.goals, initial_configuration(cfg, robot))
    # A real-time run: is the host fast enough and are the cores free? (may set servo.rate_hz: auto)
    budget = startup_budget(cfg)
    if budget["checked"]:
        log(
            f"start-up budget: servo chain {budget['chain_p50_us']:.0f} us per cycle (median, in one process), "
            f"at most {budget['highest_rate_hz']:.0f} Hz fits; running at {budget['rate_hz']:g} Hz"
        )
    layout = build_node_layout(cfg)
    specs = build_node_specs(cfg)
    if record is not None or log_consumption:  # the input versions each node consumed (a recording's, a replay's)
        layout = layout.with_rings(consumption.ring_specs({s.name: s.ports for s in specs if s.ports is not None}))
    lockstep = cfg["clock"] == "lockstep"
    servo_ns = servo_period_ns(cfg)
    if rerun is not None and rerun.enabled:
        from nasrem.viewer.viewer_node import viewer_node_spec

        specs.insert(0, viewer_node_spec(cfg, rerun, servo_ns))  # first: started first, stopped last
        if rerun.kind == "save" and rerun.path is None:
            from nasrem.viewer.rerun_mode import KEEP_RECORDINGS, prune_recordings

            # runs/ keeps the newest recordings (this run's makes one more): it does not grow without bound
            prune_recordings(KEEP_RECORDINGS - 1)
    max_ticks = None
    if lockstep:
        if duration_s <= 0:
            raise ConfigError("--duration", "a lockstep run needs a finite duration")
        max_ticks = round(duration_s * 1e9 / servo_ns) + 1
    sup = Supervisor(
        layout,
        specs,
        clock=cfg["clock"],
        base_period_ns=servo_ns,
        max_ticks=max_ticks,
        log=log,
        on_created=lambda gds: refuse_shared_cores(cfg, gds.name),  # before any node starts
    )
    mon = RunMonitor(cfg, robot)
    status = StatusLine(mon, status_interval_s) if not quiet else None
    t0 = time.monotonic()
    segment = None
    want = cfg["servo"]["cpu_dma_latency_us"]
    with CpuLatencyRequest(None if want < 0 else want) as cpu_latency:
        try:
            if cpu_latency.problem:
                log(f"no CPU latency request ({cpu_latency.problem}); wake-ups on idle CPUs are slower")
            # Starting takes seconds (each process imports Pinocchio and MuJoCo and configures): say so.
            log(
                f"starting {len(specs)} node processes ({', '.join(s.name for s in specs)}) for "
                f"{robot.name}, {cfg['td']['servo_algorithm']}, {cfg['clock']} clock"
            )
            sup.start()
            segment = sup.gds.path
            mon.attach(sup.gds)
            recorder = RunRecorder(record, cfg) if record is not None else None
            if recorder is not None:
                recorder.attach(sup.gds)
            # Ctrl-C, nasrem stop, SIGTERM: the arm comes to rest before the processes stop.
            sup.controlled_stop = ControlledStop(sup.gds, mon, cfg)
            zenoh_bridge = BridgeProcess(sup.gds.name, cfg["bridge"], log) if bridge else None

            def on_tick(health: Health) -> None:
                if zenoh_bridge is not None:
                    zenoh_bridge.poll()
                if status is not None:
                    status(health)
                else:
                    mon.drain()
                if recorder is not None:
                    recorder.drain()
                if on_poll is not None:
                    on_poll(sup, mon, health)

            code = sup.run(None if lockstep or duration_s <= 0 else duration_s, on_tick=on_tick)
            mon.drain()
            if status is not None:
                status.finish()
            summary = build_summary(cfg, mon, sup, time.monotonic() - t0, code)
            if zenoh_bridge is not None:
                summary["bridge"] = zenoh_bridge.stop()
            if recorder is not None:
                summary["recording"] = recorder.close(mon.servo_samples)
            if rerun is not None and rerun.enabled:
                run_id = sup.gds.run_id
                path = rerun.recording_path(run_id)
                summary["viewer"] = {
                    "mode": rerun.kind,
                    "recording": str(path) if path else None,
                    "url": rerun.web_url() if rerun.kind == "serve" else None,
                    "how_to_open": rerun.describe(run_id),
                }
            summary["startup_budget"] = budget
            summary["cpu_dma_latency"] = {
                "requested_us": cpu_latency.latency_us,
                "held": cpu_latency.held,
                "problem": cpu_latency.problem,
            }
            if on_end is not None:
                on_end(sup, mon, summary)
        finally:
            sup.close()
    summary["shm_leaked"] = bool(segment and Path(segment).exists())
    return summary
