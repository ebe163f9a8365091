"""The viewer process: reads the global data system with its own cursors and logs it to Rerun.

The viewer is a node like the others (:class:`~nasrem.runtime.node.Node`), but outside the servo
chain: no other node reads anything it writes, it has no ``wake_on`` records and no lockstep inputs,
so it can never hold the chain back. It runs at a slow period (``viewer.period_s``, default 0.1 s),
and every cycle drains the history rings ``hist.hw``, ``hist.sp`` and ``hist.servo`` (each reader
has its own cursor, so nothing is lost while it is less than a ring's capacity, 65 s at 1 kHz,
behind) and polls the records it shows (``stats.<node>``, ``supervisor``, ``wm.activation``,
``l2.obstacles``, ``wm.avoidance``, ``td.params``, ``cmd.request`` and the ``*.ack`` statuses);
:class:`~nasrem.viewer.recorder.Recorder` turns them into columnar Rerun batches.

Clocks:

* **real time**: the viewer wakes every period, reads what arrived, logs it. Its process runs under
  ``SCHED_IDLE`` (``viewer.idle_policy``), at a lower nice value otherwise (``viewer.nice``, +10),
  with the garbage collector enabled (it allocates every cycle and no deadline of its own matters).
  Nice +10 alone was not enough on 2 cores: a waking chain process was queued behind another chain
  process rather than put on the core the viewer held, while a core running only ``SCHED_IDLE``
  work counts as idle to the scheduler's wake-up placement. At the end of the run the supervisor stops the
  nodes in reverse start order; put the viewer *first* in the start order so it is stopped last,
  and its :meth:`ViewerNode.shutdown` drains the rings after every producer has stopped.
* **lockstep**: with no inputs the lockstep clock would let the viewer race ahead of the chain, so
  each cycle first waits (at most ``viewer.pace_timeout_s``) until the producers of the rings (their
  ``stats.<node>`` cycle) have completed the viewer's tick. That wait is one-sided: the chain never
  waits for the viewer. :meth:`ViewerNode.shutdown` waits for the producers' last tick (at most
  ``viewer.final_wait_s``) and drains, so the recording ends with the run's last servo cycle.

Config (``ctx.config``, built by :func:`viewer_node_spec`): :class:`~nasrem.config.nodes.ViewerNodeConfig`,
the run's sections (the viewer shows all of it), the Rerun mode and the ``viewer`` section.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from typing import Any

import numpy as np

from nasrem.config import validate_section
from nasrem.config.nodes import ViewerNodeConfig
from nasrem.config.sections import ViewerConfig, run_sections, section_of
from nasrem.errors import ConfigError
from nasrem.gds.record import RecordReader
from nasrem.gds.ring import RingReader
from nasrem.initial import coordinate_system
from nasrem.interfaces.recording import read_recording
from nasrem.runtime import rt
from nasrem.runtime.control import SUPERVISOR_RECORD
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.rt import RtOptions
from nasrem.runtime.schedule import Schedule
from nasrem.runtime.spec import NodeSpec, RestartPolicy
from nasrem.runtime.stats import NodeState, stats_record_name
from nasrem.viewer.blueprint import default_blueprint
from nasrem.viewer.recorder import Recorder, RecorderSettings
from nasrem.viewer.rerun_mode import RerunMode, open_recording_stream
from nasrem.wm.robot import Robot

#: Factory of the viewer node (``NodeSpec.factory``).
FACTORY = "nasrem.viewer.viewer_node:ViewerNode"
#: Its node (process) name.
NODE_NAME = "viewer"
RINGS = ("hist.hw", "hist.sp", "hist.servo")  # read in this order: the joins by tick need hw first
READ_CHUNK = 4096


def viewer_settings(overrides: dict[str, Any] | None = None) -> ViewerConfig:
    """The viewer's settings: the ``viewer`` section's defaults with ``overrides``, validated (:class:`ConfigError`)."""
    return section_of(ViewerConfig, validate_section("viewer", dict(overrides or {})))


def viewer_node_spec(
    cfg: dict[str, Any], mode: RerunMode, servo_period_ns: int, settings: dict[str, Any] | None = None
) -> NodeSpec:
    """The :class:`NodeSpec` of the viewer process for run config ``cfg`` and Rerun ``mode``.

    Insert it *first* in the node list (started first, stopped last). Its period is
    ``viewer.period_s`` rounded to whole servo ticks; it has no inputs and wakes on nothing.

    Args:
        cfg: the validated run configuration (as given to every node).
        mode: where the stream goes (must not be ``off``).
        servo_period_ns: the run's base tick [ns].
        settings: overrides of the run config's ``viewer`` section (default: that section).
    """
    if not mode.enabled:
        raise ConfigError("--rerun", "the viewer is off; do not add its node")
    s = viewer_settings({**cfg.get("viewer", {}), **(settings or {})})
    ticks = max(1, round(s.period_s * 1e9 / servo_period_ns))
    cores = cfg.get("servo", {}).get("cores")
    config = ViewerNodeConfig(run_sections(cfg), mode.to_config(), s)
    return NodeSpec(
        name=NODE_NAME,
        factory=FACTORY,
        config=config,
        schedule=Schedule(ticks * servo_period_ns, 0),
        # A viewer that cannot keep up is restarted like any node, but never judged hung while it flushes,
        # nor while a saturated host leaves a SCHED_IDLE process only its small share of a core: the
        # rings hold 65 s for it, so 30 s without a heartbeat is still a viewer that can catch up.
        restart_policy=RestartPolicy(max_restarts=2, hang_periods=50, hang_min_s=30.0),
        rt=RtOptions(cpus=tuple(int(c) for c in cores) if cores else None, gc="default", spin_ns=0),
        ports=ViewerNode.declare(config),
    )


class ViewerNode(Node):
    """Reads the rings and records of the run and logs them to Rerun (see the module docstring)."""

    name = NODE_NAME
    Config = ViewerNodeConfig

    @classmethod
    def declare(cls, config: ViewerNodeConfig) -> Ports:
        """An observer: it reads the history rings, the nodes' and the supervisor's statistics and the
        records it shows as they come, and writes nothing the node set reads (never waited for)."""
        shown = (SUPERVISOR_RECORD, "wm.activation", "l2.obstacles", "wm.avoidance", "td.params", "cmd.request")
        return Ports(watches=[*RINGS, *shown, "stats.*", "*.ack"])

    def configure(self, ctx: NodeContext) -> None:
        """Lower the CPU priority, open the Rerun stream, take the readers."""
        cfg: ViewerNodeConfig = ctx.config
        self.settings = cfg.viewer
        run = cfg.run
        self.mode = RerunMode.from_config(cfg.rerun)
        # Before Rerun starts its threads, so they inherit it; again once the stream is open.
        nice = os.getpriority(os.PRIO_PROCESS, 0) + self.settings.nice
        idle = self.settings.idle_policy and ctx.clock.kind != "lockstep"
        rt.lower_priority(nice, idle)
        self.lockstep = ctx.clock.kind == "lockstep"
        self.clock = ctx.clock
        self.base_ns = ctx.clock.base_period_ns
        robot = Robot.load(run.robot)
        self.dof = robot.dof
        layout = ctx.layout
        self.node_names = [r.name.removeprefix("stats.") for r in layout.records if r.name.startswith("stats.")]
        rate_hz = 1e9 / self.base_ns
        settings = RecorderSettings(
            servo_period_ns=self.base_ns,
            realtime=not self.lockstep,
            every_3d_ticks=max(1, round(rate_hz / self.settings.rate_3d_hz)),
            path_every_ticks=max(1, round(rate_hz / self.settings.path_rate_hz)),
        )
        joint_space = not run.td.cartesian_plan
        obstacles = bool(run.obstacles)
        cz = coordinate_system(robot, run.td.C_z)
        force = run.td.servo_algorithm == "hybrid_force"
        direction = np.asarray(run.td.force.direction, dtype=float)
        bp = default_blueprint(robot.dof, cartesian=cz.kind != "joint", obstacles=obstacles, force=force)
        self.rec, message = open_recording_stream(self.mode, ctx.run_id, bp, restarts=ctx.restarts)
        rt.lower_priority(nice, idle)
        self.message = message
        self.rec.send_recording_name(f"{run.robot} {run.td.servo_algorithm} ({ctx.clock.kind}) run {ctx.run_id}")
        self.recorder = Recorder(
            self.rec,
            robot,
            cz,
            joint_space,
            obstacles,
            self.node_names,
            settings,
            environment=run.plant.environment,
            force_direction=direction / np.linalg.norm(direction) if force else None,
        )
        self.recorder.log_static()
        if run.replay is not None:  # a replay: the recording's θ and τ beside the replayed ones
            self.recorder.log_recorded(read_recording(run.replay.path))
        # Ring readers from the oldest sample: a viewer that starts late (or restarts) loses nothing.
        self.rings: dict[str, RingReader] = {name: ctx.ring_reader(name, start="oldest") for name in RINGS}
        self.bufs = {name: r.new_buffer(READ_CHUNK) for name, r in self.rings.items()}
        self.producers = [layout.ring(name).writer for name in RINGS]
        self.stats: dict[str, RecordReader] = {n: ctx.reader(stats_record_name(n)) for n in self.node_names}
        self.stats_val = {n: r.new_value() for n, r in self.stats.items()}
        self.records: dict[str, RecordReader] = {}
        self.values: dict[str, np.ndarray] = {}
        self.seqs: dict[str, int] = {}
        acks = [r.name for r in layout.records if r.name.endswith(".ack")]
        shown = (SUPERVISOR_RECORD, "wm.activation", "l2.obstacles", "wm.avoidance", "td.params", "cmd.request")
        for rec_name in (*shown, *acks):
            if layout.has(rec_name):
                self.records[rec_name] = ctx.reader(rec_name)
                self.values[rec_name] = self.records[rec_name].new_value()
                self.seqs[rec_name] = 0
        self._closed = False
        print(f"nasrem viewer: {message}", file=sys.stderr, flush=True)

    # -- cycle -------------------------------------------------------------------------------------
    def _pace(self, tick: int, timeout_s: float) -> None:
        """Lockstep: wait until every ring producer has completed ``tick`` (or the timeout passes)."""
        deadline = time.monotonic_ns() + int(timeout_s * 1e9)
        for name in self.producers:
            r = self.stats[name]
            while r.cycle() < tick and time.monotonic_ns() < deadline:
                if self._producer_finished(name):
                    break
                r.wait_cycle_until(tick, min(deadline, time.monotonic_ns() + 50_000_000))

    def _producer_finished(self, name: str) -> bool:
        v = self.stats_val[name]
        self.stats[name].read(v)
        return int(v["state"]) in (NodeState.DONE, NodeState.FAILED)

    def cycle(self, tick: int, t_ns: int) -> None:
        """Drain the rings and poll the records (in lockstep, after the chain reached ``tick``)."""
        if self.lockstep:
            self._pace(tick, self.settings.pace_timeout_s)
        self.drain()

    def drain(self) -> int:
        """Log everything new in the rings and the records; returns the servo samples logged."""
        rec = self.recorder
        before = rec.rows["hist.servo"]
        log = {"hist.hw": rec.log_hw, "hist.sp": rec.log_sp, "hist.servo": rec.log_servo}
        while True:
            full = False
            for name in RINGS:
                buf = self.bufs[name]
                n, lost = self.rings[name].read_new(buf)
                if n or lost:
                    log[name](buf[:n], lost)
                full = full or n == len(buf)
            if not full:
                break
        self._poll_records()
        rec.flush_events()
        return rec.rows["hist.servo"] - before

    def _poll_records(self) -> None:
        rec = self.recorder
        for name, r in self.stats.items():
            r.read(self.stats_val[name])
        rec.log_node_stats(self.stats_val)
        for name, r in self.records.items():
            seq = r.seq()
            if seq == self.seqs[name] or seq & 1:
                continue
            meta = r.read(self.values[name])
            if not meta.consistent or meta.seq == 0:
                continue
            self.seqs[name] = meta.seq
            v = self.values[name]
            if name == SUPERVISOR_RECORD:
                rec.log_restarts(v["restarts"])
            elif name == "wm.activation":
                rec.log_activation(v)
            elif name == "l2.obstacles":
                rec.log_obstacles(v)
            elif name == "wm.avoidance" and int(meta.status) == 0:
                rec.log_avoidance(v)
            elif name == "td.params":
                rec.log_cz(v)
            elif name == "cmd.request":
                rec.log_request(v)
            elif name.endswith(".ack"):
                rec.log_ack(name.removesuffix(".ack"), v)

    # -- end ---------------------------------------------------------------------------------------
    def shutdown(self) -> None:
        """Final drain (lockstep: after the chain's last tick), flush and close the stream."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        try:
            end = getattr(self.clock, "end_tick", None)
            if self.lockstep and end is not None:
                self._pace(int(end) - 1, self.settings.final_wait_s)
            self.drain()
            rec = self.recorder
            lost = ", ".join(f"{k} {v}" for k, v in rec.lost.items())
            rec.log_text(rec.last_tick, f"viewer: {rec.rows['hist.servo']} servo cycles recorded (lost: {lost})")
            rec.flush_events()
        finally:
            with contextlib.suppress(Exception):
                self.rec.flush(timeout_sec=5.0)
            with contextlib.suppress(Exception):
                self.rec.disconnect()  # finalises a file sink (footer), stops a gRPC server
        # Where the recording is was said at start-up; `nasrem run` repeats it under the summary.
