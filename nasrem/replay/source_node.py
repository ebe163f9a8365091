"""The replay source: the arm's place in the node set, publishing a recording's sensor stream.

In a replay (``nasrem replay``) this node runs under the arm's name and ports (the lockstep plan and
the layout are the arm's), but instead of a plant it publishes each tick's recorded ``hw.sensors``
sample byte for byte (and appends it to ``hist.sensors``), and the recorded ``hist.hw`` row (the plant's
truth, for the run summary and the viewer). The torques the node set computes are read by no one: the
replay is open loop, the recorded sensors do not react to changed settings (``--resimulate`` runs the
plant instead). ``replay.rate`` paces it: 0 as fast as the node set goes, R: R times the servo rate.
"""

from __future__ import annotations

import time
from base64 import b64decode
from typing import Any

import numpy as np

from nasrem.config.nodes import ReplaySourceNodeConfig
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.interfaces.recording import RecordingError, read_recording
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input


class ReplaySourceNode(Node):
    """The arm replaced by its recording (module docstring)."""

    name = "arm"
    Config = ReplaySourceNodeConfig

    @classmethod
    def declare(cls, config: ReplaySourceNodeConfig) -> Ports:
        """The arm's ports (the lockstep plan and the layout stay the run's: tests/test_replay.py holds the
        two declarations equal); the commands it waits for are read by no one."""
        return Ports(
            inputs=[Input("td.command", 1)],
            watches=["fault.sensor", "replay.control"],  # (the control: --step)
            outputs=["hw.sensors", "hist.hw", "hist.sensors"],
            release_on_publish=["hw.sensors"],
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: ReplaySourceNodeConfig = ctx.config
        rec = read_recording(cfg.replay.path)
        self.ticks0 = int(rec.ticks[0])
        self.rows = rec.rows
        self.sensors_rows, self.sensors_present = rec.streams["sensors"], rec.present["sensors"]
        self.hw_rows, self.hw_present = rec.streams["hw"], rec.present["hw"]
        self.sensors = ctx.writer("hw.sensors")
        self.hist = ctx.ring_writer("hist.hw")
        self.sensors_hist = ctx.ring_writer("hist.sensors")
        if self.sensors.value.dtype != self.sensors_rows.dtype:
            raise RecordingError(rec.path, "its sensor record does not fit this robot's (another robot or version)")
        # The recorded nasrem set requests, sent again so that their owner answers them at the recorded
        # tick: the executor's in the same tick (it runs after this node), the slower nodes' (every 2+
        # ticks, before or after this node) one tick earlier.
        self.requests: dict[int, list[dict[str, Any]]] = {}
        for tick, reqs in rec.requests.items():
            for r in reqs:
                self.requests.setdefault(tick if r["owner"] == "td" else tick - 1, []).append(r)
        self._cli: GlobalDataSystem | None = None
        if self.requests or rec.inputs:
            self._cli = GlobalDataSystem.attach(ctx.segment, ctx.layout, process="l2")
        # The recorded inputs (op.device, l2.command), published again so that their consumer takes each
        # at the recorded tick: the executor's in the same tick, the operator's (every 2+ ticks) one earlier.
        self.inputs: dict[int, list[tuple[str, bytes]]] = {}
        for tick, events in rec.inputs.items():
            for e in events:
                at = tick if e["record"] == "l2.command" else tick - 1
                self.inputs.setdefault(at, []).append((e["record"], b64decode(e["bytes"])))
        self._teleop: GlobalDataSystem | None = None
        if any(r == "op.device" for events in self.inputs.values() for r, _ in events):
            # as op.device's writer in this layout: nasrem teleop, or the bridge for a remote device
            device_writer = ctx.layout.record("op.device").writer
            self._teleop = GlobalDataSystem.attach(ctx.segment, ctx.layout, process=device_writer)
        # --step: ticks are published up to replay.control's allowed_tick, the supervisor moving it on.
        self.stepped = cfg.replay.step
        self.control = ctx.reader("replay.control")
        self._control = self.control.new_value()
        self._heartbeat = ctx.heartbeat
        rate = cfg.replay.rate
        self.pace_ns = round(ctx.schedule.period_ns / rate) if rate > 0 else 0
        self.t0_ns = time.monotonic_ns()
        self._publish_row(-1)

    def _publish_inputs(self, tick: int) -> None:
        for record, raw in self.inputs.get(tick, ()):
            handle = self._teleop if record == "op.device" else self._cli
            assert handle is not None
            w = handle.writer(record)
            w.value[...] = np.frombuffer(raw, dtype=w.value.dtype).reshape(w.value.shape)
            w.publish(tick, Status.OK)

    def _publish_row(self, tick: int) -> None:
        self._publish_inputs(tick)
        if self._cli is not None and tick in self.requests:
            w = self._cli.writer("cmd.request")
            for r in self.requests[tick]:
                v = w.value
                v["request_id"], v["key"], v["value"], v["pid"] = r["id"], r["key"].encode(), r["value"].encode(), 0
                w.publish(r["id"], Status.OK)
        i = tick - self.ticks0
        if not 0 <= i < self.rows:
            return
        if self.sensors_present[i]:
            row = self.sensors_rows[i]
            self.sensors.value[...] = row
            self.sensors.publish(tick, Status.OK, int(row["t_sample_ns"]))
            self.sensors_hist.append(self.sensors.value)
        if tick >= 0 and self.hw_present[i]:
            self.hist.append(self.hw_rows[i : i + 1])

    def shutdown(self) -> None:
        for handle in (self._cli, self._teleop):
            if handle is not None:
                handle.close()
        self._cli = self._teleop = None

    def _wait_for_step(self, tick: int) -> None:
        """Wait (beating the heartbeat) until the supervisor allows ``tick`` (``--step``)."""
        while True:
            meta = self.control.read(self._control)
            if meta.seq and int(self._control["allowed_tick"]) >= tick:
                return
            if self._heartbeat is not None:
                self._heartbeat()
            time.sleep(0.02)

    def cycle(self, tick: int, t_ns: int) -> None:
        if self.stepped:
            self._wait_for_step(tick)
        if self.pace_ns:
            wait = self.t0_ns + (tick + 1) * self.pace_ns - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait * 1e-9)
        self._publish_row(tick)
