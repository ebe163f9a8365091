"""Level-1 Sensory Processing's process (§2.1, §3): raw readings in, filtered readings out.

Each servo tick: read the arm's sample (``hw.sensors``), run the comparators and the joint filter
(:class:`~nasrem.sp.joint_processing.JointSensoryProcessing`) and the wrist's temporal integration,
publish ``sp.joint_state`` and ``sp.wrist`` and append both to the ``hist.sp`` history. SP obeys the
world model's requests (``wm.sp_request``: start/end criteria, update rate, filter and comparator
parameters); with none it runs the continuous default mode of §2.1. The filter designs World Modeling
switches between from TD's feedback (``sp.retune``) are designed at start, so a switch costs a cycle nothing.

Status: ``OK``; ``ERROR`` when a joint's readings have been rejected ``fault_after_cycles`` times in a
row (the executor then holds); wrist ``STALE`` when no good gauge reading arrived for
``sp.wrist.dropout_after_s``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from nasrem.config.nodes import SPNodeConfig
from nasrem.description.robot_description import RobotDescription
from nasrem.gds.record import ReadMeta
from nasrem.gds.status import Status
from nasrem.gds.views import FieldCopies, FieldViews
from nasrem.requests import publish_ack
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input
from nasrem.sp.joint_processing import FilterParameters, JointSensoryProcessing, WristSensoryProcessing
from nasrem.wm.actuators import ActuatorTransmission
from nasrem.wm.wrist_sensor import wrist_sensor

#: The numbers of a ``wm.sp_request`` that must be finite and >= 0.
_REQUEST_NUMBERS = (
    "position_std_rad",
    "velocity_std_rad_s",
    "accel_std_rad_s2",
    "max_jump_rad",
    "limit_margin_rad",
    "max_velocity_rad_s",
)


def filter_parameters_from_request(req: np.ndarray) -> FilterParameters:
    """The filter and comparator parameters of a ``wm.sp_request``; raises ValueError naming every
    field out of range (a non-finite or negative number, an unknown filter kind, no fault threshold):
    SP does not design a filter from a record it cannot trust."""
    bad = [n for n in _REQUEST_NUMBERS if not (math.isfinite(float(req[n])) and float(req[n]) >= 0.0)]
    if int(req["filter_kind"]) not in (0, 1):
        bad.append("filter_kind")
    if int(req["fault_after_cycles"]) < 1:
        bad.append("fault_after_cycles")
    if bad:
        raise ValueError(f"wm.sp_request {int(req['request_id'])}: {', '.join(bad)} out of range")
    return FilterParameters(
        kind="kalman" if int(req["filter_kind"]) == 1 else "none",
        position_std_rad=float(req["position_std_rad"]) or None,
        velocity_std_rad_s=float(req["velocity_std_rad_s"]),
        accel_std_rad_s2=float(req["accel_std_rad_s2"]),
        max_jump_rad=float(req["max_jump_rad"]),
        limit_margin_rad=float(req["limit_margin_rad"]),
        max_velocity_rad_s=float(req["max_velocity_rad_s"]),
        fault_after_cycles=int(req["fault_after_cycles"]),
    )


class SensoryProcessingNode(Node):
    """Level-1 SP for the joints and the wrist (see the module docstring)."""

    name = "sp"
    Config = SPNodeConfig

    @classmethod
    def declare(cls, config: SPNodeConfig) -> Ports:
        """The arm's sample of the tick, and World Modeling's requests as of the tick before."""
        return Ports(
            inputs=[Input("hw.sensors", 0), Input("wm.sp_request", 1)],
            outputs=["sp.joint_state", "sp.wrist", "hist.sp", "sp.ack"],
            release_on_publish=["sp.joint_state", "sp.wrist"],
            wake_on=["hw.sensors"],
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: SPNodeConfig = ctx.config
        desc = RobotDescription.load(cfg.robot)
        dt = ctx.schedule.period_ns * 1e-9
        lo, hi = desc.position_limits()
        transmission = ActuatorTransmission([lk.motor.gear_ratio for lk in desc.links], desc.sensors.encoders.coupling)
        self.joints = JointSensoryProcessing(
            dt,
            transmission,
            desc.sensors.encoders.counts_per_rev,
            lo,
            hi,
            FilterParameters.from_config(cfg.sp),
        )
        if cfg.sp.retune.enabled:  # the quieter filter World Modeling will ask for: designed now, not mid-run
            self.joints.prepare(replace(self.joints.params, accel_std_rad_s2=cfg.sp.retune.still_accel_std_rad_s2))
        # The wrist's calibration R_w from the robot's sensor data sheet (the plant reads the same sheet
        # with its own model of the sensor).
        w = cfg.sp.wrist
        self.wrist = WristSensoryProcessing(
            wrist_sensor(desc.sensors.wrist), w.window, w.max_residual, w.residual_floor
        )
        self.dropout_ticks = max(1, round(w.dropout_after_s / dt))
        self.hw = ctx.reader("hw.sensors")
        self.raw = self.hw.new_value()
        self.raw_meta = ReadMeta()
        self.req_reader = ctx.reader("wm.sp_request")
        self.req = self.req_reader.new_value()
        self.req_meta = ReadMeta()
        self.req_seq = 0
        self.start_tick, self.end_tick, self.rate_divider = 0, -1, 1
        self.wrist_rate_divider = 1  # of the processed readings; 1 while TD's law uses the wrench
        self.ack = ctx.writer("sp.ack")
        self.joint_out = ctx.writer("sp.joint_state")
        self.wrist_out = ctx.writer("sp.wrist")
        self.hist = ctx.ring_writer("hist.sp")
        self.sample = self.hist.new_sample()
        self.last_wrist_good = -1
        self.wrist_fresh = False
        self.wrist_tick = -1
        self.last_src_tick = -2
        self.last_sim_ns = -1
        self.period_ns = ctx.schedule.period_ns
        self._raw = FieldViews(self.raw)
        self._joint = FieldViews(self.joint_out.value)
        self._wrist = FieldViews(self.wrist_out.value)
        self._hist = FieldViews(self.sample)
        self._ids_copied = False
        self._wrist.window[...] = self.wrist.window  # changes only with a WM request
        j, v = self.joints, self._joint
        self._joint_copies = FieldCopies(
            [(v.q, j.q), (v.qd, j.qd), (v.tau, j.tau), (v.valid, j.valid), (v.reject_flags, j.reject_flags)]
        )
        self._make_hist_copies()

    def _make_hist_copies(self) -> None:
        """The history sample's copies of the joints' and the wrist's state (again when the wrist's
        processing is replaced: a new window)."""
        j, h = self.joints, self._hist
        self._hist_copies = FieldCopies(
            [(h.q_raw, j.q_raw), (h.q, j.q), (h.qd, j.qd), (h.valid, j.valid), (h.wrench, self.wrist.wrench)]
        )

    def _apply_request(self, tick: int) -> None:
        """A new ``wm.sp_request``: applied, or refused with the request in force kept; either way SP's
        status for it on ``sp.ack`` (§2)."""
        if self.req_reader.seq() == self.req_seq:
            return
        meta = self.req_reader.read(self.req, self.req_meta)
        if meta.seq == 0 or not meta.consistent:
            return
        self.req_seq = meta.seq
        r = self.req
        try:
            params = filter_parameters_from_request(r)
        except ValueError as exc:
            self._acknowledge(int(r["request_id"]), Status.ERROR, str(exc), tick)
            return
        self.start_tick, self.end_tick = int(r["start_tick"]), int(r["end_tick"])
        self.rate_divider = max(1, int(r["rate_divider"]))
        self.wrist_rate_divider = max(1, int(r["wrist_rate_divider"]))
        if params != self.joints.params:
            self.joints.set_parameters(params)
        window = max(1, int(r["wrist_window"]))
        if window != self.wrist.window:
            old = self.wrist
            self.wrist = WristSensoryProcessing(old.wrist, window, old.max_residual, old.residual_floor)
            self._wrist.window[...] = window
            self._make_hist_copies()
        end = "continuous" if self.end_tick < 0 else f"to tick {self.end_tick}"
        said = (
            f"readings from tick {self.start_tick} {end}, every {self.rate_divider}, the wrist's every "
            f"{self.wrist_rate_divider * self.rate_divider}; filter and comparators set"
        )
        self._acknowledge(int(r["request_id"]), Status.OK, said, tick)

    def _acknowledge(self, request_id: int, status: int, message: str, tick: int) -> None:
        publish_ack(self.ack, request_id, status, message, tick)

    def cycle(self, tick: int, t_ns: int) -> None:
        self._apply_request(tick)
        meta = self.hw.read(self.raw, self.raw_meta)
        src = int(self._raw.tick)
        if meta.seq == 0 or src == self.last_src_tick or not meta.consistent:
            return  # nothing new from the arm (real time: it is late); publish nothing stale as fresh
        self.last_src_tick = src
        in_window = src >= self.start_tick and (self.end_tick < 0 or src <= self.end_tick)
        if not in_window or src % self.rate_divider:
            return
        # The time between this sample and the last one processed, in periods, from the plant's own
        # clock: ticks can jump while the plant advanced one period (a late arm skips a tick number).
        # Samples not processed (missed, outside the window, skipped by the rate divider) are part of
        # the gap the filter predicts over.
        sim_ns = int(self._raw.sim_time_ns)
        gap = max(1, round((sim_ns - self.last_sim_ns) / self.period_ns)) if self.last_sim_ns >= 0 else 1
        self.last_sim_ns = sim_ns
        raw = self._raw
        j = self.joints
        if not self._ids_copied:  # sensor ids travel with the readings (§2.1); fixed for a run
            self._joint.sensor_ids[:] = raw.sensor_ids[: 3 * j.n]
            self._ids_copied = True
        j.process(raw.counts, raw.qd, raw.tau, gap)
        v = self._joint
        v.src_tick[...] = src
        v.sample[...] = sim_ns // self.period_ns
        v.t_sample_ns[...] = raw.t_sample_ns
        self._joint_copies.copy()  # q, qd, tau, valid, reject_flags
        v.fault[...] = j.fault
        v.rejections_total[...] = j.rejections_total
        self.joint_out.publish(src, Status.ERROR if j.fault else Status.OK)
        # The wrist after the joints: the servo chain (the executor) starts on the joint state.
        every = self.wrist_rate_divider * self.rate_divider
        if src % every == 0:
            self._process_wrist(raw.gauges, src, every)
        h = self._hist
        h.tick[...] = src
        self._hist_copies.copy()  # q_raw, q, qd, valid, wrench
        h.wrist_valid[...] = self.wrist_fresh
        h.wrist_tick[...] = self.wrist_tick
        self.hist.append(self.sample)

    def _process_wrist(self, gauges: np.ndarray, src: int, every: int) -> None:
        """The wrist's reading of sample ``src``, one in ``every`` samples: ``sp.wrist`` is stale once no
        good reading came for ``sp.wrist.dropout_after_s`` after the one expected."""
        self.wrist.process(gauges)
        self.wrist_tick = src
        if self.wrist.valid:
            self.last_wrist_good = src
        w = self._wrist
        self.wrist_fresh = self.last_wrist_good >= 0 and src - self.last_wrist_good <= self.dropout_ticks + every - 1
        w.src_tick[...] = src
        w.wrench[:] = self.wrist.wrench
        w.valid[...] = self.wrist_fresh
        w.last_good_tick[...] = self.last_wrist_good
        self.wrist_out.publish(src, Status.OK if self.wrist_fresh else Status.STALE)
