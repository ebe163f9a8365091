"""What the supervisor reads of a run while it goes: every sample of the history rings, the tracking error
against the plan, the sensor-to-torque latency, safety events."""

from __future__ import annotations

import hashlib
import math
from collections import deque
from typing import Any

import numpy as np

from nasrem.config.sections import run_sections
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.ring import RingReader
from nasrem.initial import coordinate_system
from nasrem.interfaces.vocabulary import DRIVE_BRAKING, DRIVE_OFF, HoldReason, Mode, overload_causes
from nasrem.run.force_metrics import ForceRecorder
from nasrem.td.planner import JointTrajectory, make_trajectory
from nasrem.wm.avoidance import ObstacleAvoidance, Sphere
from nasrem.wm.kinematics import CzKinematics
from nasrem.wm.robot import Robot

TAIL_S = 10.0


READ_CHUNK = 4096


class _Accumulator:
    """Sum of squares, count and max of a scalar stream, plus per-second buckets for a tail window."""

    def __init__(self, rate_hz: float) -> None:
        self.sum_sq = 0.0
        self.count = 0
        self.max = 0.0
        self.rate_hz = rate_hz
        self.buckets: deque[tuple[int, float, int]] = deque()

    def add(self, ticks: np.ndarray, values: np.ndarray) -> None:
        if values.size == 0:
            return
        sq = values * values
        self.sum_sq += float(sq.sum())
        self.count += int(values.size)
        self.max = max(self.max, float(values.max()))
        seconds = (ticks / self.rate_hz).astype(np.int64)
        for sec in np.unique(seconds):
            m = seconds == sec
            if self.buckets and self.buckets[-1][0] == sec:
                s0, s1, c = self.buckets.pop()
                self.buckets.append((s0, s1 + float(sq[m].sum()), c + int(m.sum())))
            else:
                self.buckets.append((int(sec), float(sq[m].sum()), int(m.sum())))
        while self.buckets and self.buckets[-1][0] - self.buckets[0][0] >= TAIL_S:
            self.buckets.popleft()

    def rms(self) -> float | None:
        return math.sqrt(self.sum_sq / self.count) if self.count else None

    def tail_rms(self) -> float | None:
        s = sum(b[1] for b in self.buckets)
        c = sum(b[2] for b in self.buckets)
        return math.sqrt(s / c) if c else None


class RunMonitor:
    """Reads the history rings during the run and accumulates the summary (see the module docstring)."""

    def __init__(self, cfg: dict[str, Any], robot: Robot) -> None:
        self.cfg = cfg
        self.robot = robot
        self.dof = robot.dof
        self.rate_hz = cfg["servo"]["rate_hz"]
        self.joint_space = cfg["td"]["trajectory"]["space"] == "joint"
        td = run_sections(cfg).td
        self.kin_true = CzKinematics(robot, coordinate_system(robot, td.C_z))
        self.kin_des = CzKinematics(robot, coordinate_system(robot, td.C_z))
        #: The force task's samples (hybrid_force), for the summary's force section.
        self.force = (
            ForceRecorder(cfg, self.kin_true.R_ref_world) if cfg["td"]["servo_algorithm"] == "hybrid_force" else None
        )
        self.joint_err = _Accumulator(self.rate_hz)
        self.cart_err = _Accumulator(self.rate_hz)
        self.torque_limits = robot.torque_limits
        self.servo_samples = 0
        self.hw_samples = 0
        self.lost = {"hist.hw": 0, "hist.servo": 0}
        self.latency_ns: list[np.ndarray] = []
        self.torque_limit_violations = 0
        self.saturation_cycles = 0
        self.hold_cycles = 0
        self.brake_cycles = 0
        self.last_drive = DRIVE_OFF
        #: Safety events in the order seen: the executor's holds and resumes, the arm's brakes and releases.
        self.events: list[dict[str, Any]] = []
        self.last_mode = int(Mode.STARTING)
        self.last_reason = int(HoldReason.NO_DATA)
        #: The latency supervisor: its bits on the newest servo sample, the holds it made, and the
        #: oldest sample a command was published for [ns].
        self.overload_now = 0
        self.overload_events = 0
        self.max_command_age_ns = 0
        #: The sample at which the executor held for a stop on purpose (run.stop), once it has.
        self.stopped_tick: int | None = None
        self.peak_qd = np.zeros(self.dof)
        #: sha256 over every servo sample's commanded torque, in tick order (lockstep: bit-identical runs)
        self.servo_digest = hashlib.sha256()
        # The reference the errors are against: the set point job assignment commanded for each sample
        # (the planner's, paused while the executor holds, or the operator's), joined by tick with the
        # plant's true state.
        self.trajectory = make_trajectory(td.trajectory)
        self.operator_reference = True
        cap = 1 << 16
        self._cap = cap
        self._hw_tick = np.full(cap, -1, dtype=np.int64)
        self._servo_tick = np.full(cap, -1, dtype=np.int64)
        self._q_true = np.zeros((cap, self.dof))
        self._q_ref = np.zeros((cap, self.dof))
        self._x_ref = np.zeros((cap, 3))
        self._hw_last = -1
        self._servo_last = -1
        self._next_eval = 0
        self.unmatched = 0
        # Clearance of the true links to the configured spheres (the avoidance quality bar).
        self.clearance = [
            ObstacleAvoidance(robot, [Sphere(tuple(o["center"]), o["radius"])], eta=o["eta"], rho0_m=o["rho0"])
            for o in cfg["obstacles"]
        ]
        self.min_clearance_m = math.inf
        self._hw: RingReader | None = None
        self._servo: RingReader | None = None
        self.last_error_rad = float("nan")
        self.last_tick = -1

    def attach(self, gds: GlobalDataSystem) -> None:
        self._hw = gds.ring_reader("hist.hw", start="oldest")
        self._servo = gds.ring_reader("hist.servo", start="oldest")
        self._hw_buf = self._hw.new_buffer(READ_CHUNK)
        self._servo_buf = self._servo.new_buffer(READ_CHUNK)

    def drain(self) -> None:
        """Read everything new from both rings (servo first, so the join finds its set points)."""
        assert self._hw is not None and self._servo is not None
        while True:
            n, lost = self._servo.read_new(self._servo_buf)
            self.lost["hist.servo"] += lost
            if n:
                self._on_servo(self._servo_buf[:n])
            m, lost = self._hw.read_new(self._hw_buf)
            self.lost["hist.hw"] += lost
            if m:
                self._on_hw(self._hw_buf[:m])
                self._hw_last = int(self._hw_buf[m - 1]["tick"])
            if self.operator_reference:
                self._join()
            if n < READ_CHUNK and m < READ_CHUNK:
                return

    def _on_servo(self, s: np.ndarray) -> None:
        self.servo_samples += len(s)
        if self.force is not None:
            self.force.on_servo(s)
        self.servo_digest.update(np.ascontiguousarray(s["tau"]).tobytes())
        ticks = s["src_tick"]
        if self.operator_reference:
            slot = ticks % self._cap
            self._servo_tick[slot] = ticks
            self._q_ref[slot] = s["q_d"]
            self._x_ref[slot] = s["x_d"]
            self._servo_last = int(ticks[-1])
        demand = np.abs(s["tau_demand"]) > self.torque_limits
        self.saturation_cycles += int(demand.any(axis=1).sum())
        self.hold_cycles += int((s["mode"] == Mode.HOLD).sum())
        self.overload_now = int(s["overload"][-1])
        self.max_command_age_ns = max(self.max_command_age_ns, int(s["command_age_ns"].max()))
        modes, reasons = s["mode"], s["hold_reason"]
        # Where mode or reason differ from the sample before (the first against the last chunk's).
        prev_modes = np.concatenate(([self.last_mode], modes[:-1]))
        prev_reasons = np.concatenate(([self.last_reason], reasons[:-1]))
        change = np.flatnonzero((modes != prev_modes) | (reasons != prev_reasons))
        for i in change:
            m, r = int(modes[i]), int(reasons[i])
            if m == self.last_mode and r == self.last_reason:
                continue
            if m == Mode.HOLD or self.last_mode == Mode.HOLD:
                event = {
                    "tick": int(ticks[i]),
                    "t_s": round(int(ticks[i]) / self.rate_hz, 4),
                    "source": "executor",
                    "event": "hold" if m == Mode.HOLD else "resume",
                    "reason": HoldReason(r).name.lower() if m == Mode.HOLD else None,
                }
                if m == Mode.HOLD and r == HoldReason.STOPPED and self.stopped_tick is None:
                    self.stopped_tick = int(ticks[i])
                if m == Mode.HOLD and r in (HoldReason.OVERLOAD, HoldReason.STALE_STATE):
                    # what the latency supervisor found exceeded (a stale state trips it too)
                    event["exceeded"] = overload_causes(int(s["overload"][i])) or ["state_age"]
                    if self.last_reason not in (HoldReason.OVERLOAD, HoldReason.STALE_STATE) or self.last_mode != m:
                        self.overload_events += 1
                self.events.append(event)
            self.last_mode, self.last_reason = m, r

    def _on_hw(self, h: np.ndarray) -> None:
        self.hw_samples += len(h)
        if self.force is not None:
            self.force.on_hw(h)
        ticks = h["tick"]
        self.last_tick = int(ticks[-1])
        over = np.abs(h["tau_applied"]) > self.torque_limits * (1 + 1e-9)
        self.torque_limit_violations += int(over.any(axis=1).sum())
        lat = h["latency_ns"]
        if (lat >= 0).any():
            self.latency_ns.append(lat[lat >= 0].copy())
        np.maximum(self.peak_qd, np.abs(h["qd_true"]).max(axis=0), out=self.peak_qd)
        self._on_drive_state(ticks, h["drive_state"])
        for c in self.clearance:
            for q in h["q_true"][::5]:  # every 5th sample: ρ changes by < 1 mm in 5 ms here
                self.min_clearance_m = min(self.min_clearance_m, c.distance(q))
        if self.operator_reference:
            slot = ticks % self._cap
            self._hw_tick[slot] = ticks
            self._q_true[slot] = h["q_true"]
            return
        self._evaluate(ticks, h["q_true"], None, None)

    def _on_drive_state(self, ticks: np.ndarray, drive: np.ndarray) -> None:
        """The arm's command watchdog: count its brake cycles, an event where it starts or stops braking."""
        braking = drive == DRIVE_BRAKING
        self.brake_cycles += int(braking.sum())
        before = np.empty_like(braking)
        before[0] = self.last_drive == DRIVE_BRAKING
        before[1:] = braking[:-1]
        for i in np.flatnonzero(braking != before):
            self.events.append(
                {
                    "tick": int(ticks[i]),
                    "t_s": round(int(ticks[i]) / self.rate_hz, 4),
                    "source": "arm",
                    "event": "brake" if braking[i] else "release",
                    "reason": "command_timeout" if braking[i] else None,
                }
            )
        self.last_drive = int(drive[-1])

    def _evaluate(
        self, ticks: np.ndarray, q_true: np.ndarray, q_ref: np.ndarray | None, x_ref: np.ndarray | None
    ) -> None:
        """Tracking errors of the plant's true state against a reference: the planner at each sample's
        time (autonomous), or the set point job assignment actually commanded (teleoperation, shared).

        A joint-space reference is handled for all samples at once but for the forward kinematics: the
        monitor runs in the supervisor beside the servo chain on the same cores, and its bursts (~1.5 ms
        per 50 ms poll sample by sample) showed in the chain's latency tail."""
        traj = self.trajectory
        if isinstance(traj, JointTrajectory):
            ref = traj.positions(ticks / self.rate_hz) if q_ref is None else q_ref
            err = np.abs(ref - q_true).max(axis=1)
            gap = np.empty((len(ticks), 3))
            for i in range(len(ticks)):
                gap[i] = self.kin_des.update_pose(ref[i])[:3, 3]
                gap[i] -= self.kin_true.update_pose(q_true[i])[:3, 3]
            self.joint_err.add(ticks, err)
            self.last_error_rad = float(err[-1])
            self.cart_err.add(ticks, np.sqrt(np.einsum("ij,ij->i", gap, gap)))
            return
        # A Cartesian plan: the tool position against the plan's (sampled one by one) or the commanded.
        cart = np.full(len(ticks), np.nan)
        for i in range(len(ticks)):
            if q_ref is None:
                traj.sample(int(ticks[i]) / self.rate_hz)
                xr = traj.T[:3, 3]
            elif x_ref is not None:
                xr = x_ref[i]
            else:
                continue
            cart[i] = np.linalg.norm(xr - self.kin_true.update_pose(q_true[i])[:3, 3])
        self.cart_err.add(ticks, cart)

    def _join(self) -> None:
        """Operator modes: evaluate every tick both rings have delivered, in order."""
        upto = min(self._hw_last, self._servo_last)
        k0 = self._next_eval
        if upto < k0:
            return
        ticks = np.arange(k0, upto + 1)
        slot = ticks % self._cap
        ok = (self._hw_tick[slot] == ticks) & (self._servo_tick[slot] == ticks)
        self.unmatched += int((~ok).sum())
        if ok.any():
            s = slot[ok]
            self._evaluate(ticks[ok], self._q_true[s], self._q_ref[s], self._x_ref[s])
        self._next_eval = upto + 1

    def latency_percentiles_us(self) -> dict[str, float] | None:
        if not self.latency_ns:
            return None
        lat = np.concatenate(self.latency_ns) / 1e3
        return {
            "p50": round(float(np.percentile(lat, 50)), 1),
            "p99": round(float(np.percentile(lat, 99)), 1),
            "p999": round(float(np.percentile(lat, 99.9)), 1),
            "max": round(float(lat.max()), 1),
            "samples": int(lat.size),
        }
