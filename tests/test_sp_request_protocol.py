"""The WM → SP request protocol (TN 1258 §2.1): start/end criteria, update rate, wrist window, filter.

The real SP node is stepped in this process (:class:`nasrem.inprocess.InProcessNodeSet`, lockstep);
the test plays the arm (it writes ``hw.sensors``: exact or quantised encoder counts of a motion it
chooses, and wrist gauges) and the coordinator (it writes ``wm.sp_request`` as
:func:`~nasrem.wm.nodes.coordinator_node.sp_request_from_config` fills it, then changes fields). The
coordinator publishes at its tick k after SP ran k (the lockstep plan's back-pressure: SP reads the
request with lag 1), so a request takes effect for SP's sample of tick k + 1; one test runs the real
coordinator node and sends it ``nasrem set`` requests to show that timing end to end.

The references are the protocol's own words (publish within [start, end], end = -1 forever; every
k-th sample; the wrist wrench is the mean of the last ``window`` readings, F = R_w (W - W₀), in
numpy), and for the filter the closed form: exact readings of a constant-velocity motion are tracked
with zero error by the constant-velocity model, whatever the sample period.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.config.sections import run_sections
from nasrem.description.robot_description import RobotDescription
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.records import record_dtypes
from nasrem.requests import send_request
from nasrem.sp.joint_processing import REJECT_JUMP
from nasrem.sp.sp_node import filter_parameters_from_request
from nasrem.wm.nodes.coordinator_node import SP_ACK_TIMEOUT_S, sp_request_from_config
from nasrem.wm.wrist_sensor import wrist_sensor

PUMA = Path(__file__).resolve().parents[1] / "configs" / "puma.yaml"
Q0 = np.array([0.1, -0.2, 0.3, 0.2, -0.3, 0.4])  # [rad] inside the PUMA's limits


class SpBench:
    """SP alone on a segment, with the test as its arm and its coordinator (or the real coordinator)."""

    def __init__(self, with_coordinator: bool = False) -> None:
        self.cfg = load_config(PUMA)
        names = ("sp", "coordinator") if with_coordinator else ("sp",)
        self.ns = InProcessNodeSet(self.cfg, "lockstep", names=names)
        self.node = next(node for spec, node, _ in self.ns.nodes if spec.name == "sp")
        self.handles = [GlobalDataSystem.attach(self.ns.gds.name, self.ns.layout, "arm")]
        self.hw = self.handles[0].writer("hw.sensors")
        if with_coordinator:
            self.handles.append(GlobalDataSystem.attach(self.ns.gds.name, self.ns.layout, "l2"))
            self.cli = self.handles[-1]
            self.ack = self.ns.gds.reader("wm.ack")
        else:
            self.handles.append(GlobalDataSystem.attach(self.ns.gds.name, self.ns.layout, "coordinator"))
            self.req = self.handles[-1].writer("wm.sp_request")
        self.joint, self.wrist = self.ns.gds.reader("sp.joint_state"), self.ns.gds.reader("sp.wrist")
        self.joint_value, self.wrist_value = self.joint.new_value(), self.wrist.new_value()
        self.hist = self.ns.gds.ring_reader("hist.sp", start="oldest")
        desc = RobotDescription.load(self.cfg["robot"])
        # The arm's encoders, from the robot's data sheet: θ = diag(1/G) 2π counts / cpr.
        self.gears = np.array([lk.motor.gear_ratio for lk in desc.links])
        self.cpr = float(desc.sensors.encoders.counts_per_rev)
        gauges = wrist_sensor(desc.sensors.wrist)
        self.R_w, self.W0 = np.array(gauges.calibration), np.array(gauges.offsets)
        self.dt = 1.0 / self.cfg["servo"]["rate_hz"]
        self.tick = -1
        self.request_id = 1

    def close(self) -> None:
        for g in self.handles:
            g.close()
        self.ns.close()

    def counts(self, q: np.ndarray, quantise: bool = False) -> np.ndarray:
        c = q * self.gears * self.cpr / (2 * np.pi)
        return np.rint(c) if quantise else c

    def step(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        gauges: np.ndarray | None = None,
        quantise: bool = False,
    ) -> bool:
        """The arm's sample of the next tick, then SP's cycle; True when SP published it."""
        self.tick += 1
        k = self.tick
        v = self.hw.value
        v["tick"] = k
        v["sim_time_ns"] = v["t_sample_ns"] = k * self.ns.base_ns
        v["counts"][:] = self.counts(q, quantise)
        v["qd"][:] = qd
        v["tau"][:] = 0.0
        v["gauges"][:] = self.W0 if gauges is None else gauges
        self.hw.publish(k, Status.OK)
        seq = self.joint.seq()
        self.ns.step(k)
        published = self.joint.seq() != seq
        self.joint.read(self.joint_value)
        self.wrist.read(self.wrist_value)
        if published:
            assert int(self.joint_value["src_tick"]) == k and int(self.wrist_value["src_tick"]) == k
        return published

    def still(self, ticks: int) -> list[int]:
        """``ticks`` samples of the arm at rest at Q0; the ticks SP published."""
        return [self.tick for _ in range(ticks) if self.step(Q0, np.zeros(6))]

    def request(self, **fields: Any) -> None:
        """Publish a request as the coordinator does at the current tick (SP applies it at the next)."""
        self.request_id += 1
        v = self.req.value
        sp_request_from_config(v, run_sections(self.cfg).sp, self.cfg["servo"]["rate_hz"], self.request_id)
        for name, value in fields.items():
            v[name] = value
        self.req.publish(self.tick, Status.OK)

    def hist_ticks(self) -> list[int]:
        buf = self.hist.new_buffer(4096)
        count, lost = self.hist.read_new(buf)
        assert lost == 0
        return buf[:count]["tick"].tolist()


@pytest.fixture
def bench() -> Iterator[SpBench]:
    b = SpBench()
    try:
        yield b
    finally:
        b.close()


def ramp(bench: SpBench, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The next tick's exact state of a constant-velocity motion through Q0 at tick 0."""
    t = (bench.tick + 1) * bench.dt
    return Q0 + v * t, v


# ---- start / end ------------------------------------------------------------------------------------
def test_without_a_request_and_with_the_default_one_sp_processes_every_sample(bench: SpBench) -> None:
    """§2.1's default mode, continuous: before any request, and with the coordinator's configured one
    (start 0, end -1, every sample)."""
    assert bench.still(10) == list(range(10))
    bench.request()
    assert bench.still(10) == list(range(10, 20))
    assert bench.hist_ticks() == list(range(20))
    assert bench.joint.read(bench.joint_value).status == Status.OK


def test_sp_publishes_only_from_start_to_end_and_end_minus_one_is_forever(bench: SpBench) -> None:
    bench.still(10)
    bench.request(start_tick=20, end_tick=40)  # at tick 9: in force from tick 10
    assert bench.still(51) == list(range(20, 41))  # ticks 10 … 60
    bench.request(start_tick=70, end_tick=-1)
    assert bench.still(140) == list(range(70, 201))  # ticks 61 … 200
    assert bench.hist_ticks() == list(range(10)) + list(range(20, 41)) + list(range(70, 201))
    # sp.wrist follows the same criteria
    assert int(bench.wrist_value["src_tick"]) == 200


def test_a_start_in_the_past_takes_effect_at_once_and_an_end_in_the_past_stops_sp(bench: SpBench) -> None:
    bench.still(30)
    bench.request(start_tick=5, end_tick=-1)
    assert bench.still(5) == list(range(30, 35))
    bench.request(start_tick=0, end_tick=20)
    assert bench.still(20) == []


# ---- the update rate ----------------------------------------------------------------------------------
@pytest.mark.parametrize("divider", [2, 3, 5])
def test_the_rate_divider_publishes_every_kth_sample(bench: SpBench, divider: int) -> None:
    bench.still(10)
    bench.request(rate_divider=divider)
    published = bench.still(300)  # ticks 10 … 309
    assert np.all(np.diff(published) == divider)
    assert published[0] < 10 + divider and published[-1] > 309 - divider
    bench.request(rate_divider=1)
    assert bench.still(10) == list(range(310, 320))


@pytest.mark.parametrize("divider", [0, -3])
def test_a_rate_divider_below_one_is_taken_as_one(bench: SpBench, divider: int) -> None:
    """sp_node clamps it (``max(1, rate_divider)``): every sample, no error."""
    bench.still(5)
    bench.request(rate_divider=divider)
    assert bench.still(20) == list(range(5, 25))


def test_with_a_rate_divider_the_filter_still_tracks_a_ramp_with_zero_error(bench: SpBench) -> None:
    """Exact readings of a constant-velocity motion: the constant-velocity model's estimate converges to
    the truth at any sample period; after 2000 ticks (500 processed samples, ρ((I - K) F) ≤ 0.94 for a
    4 ms period) to 1e-6 rad/s and 1e-9 rad."""
    v = np.array([0.3, 0.2, 0.2, 0.3, -0.3, 0.2])  # [rad/s]: 2 s of it stay inside the limits
    bench.request(rate_divider=4)
    for _ in range(2000):
        q, qd = ramp(bench, v)
        if bench.step(q, qd):
            assert bench.joint_value["valid"].all() and not bench.joint_value["fault"]
    src = int(bench.joint_value["src_tick"])
    np.testing.assert_allclose(bench.joint_value["qd"], v, rtol=0, atol=1e-6)
    np.testing.assert_allclose(bench.joint_value["q"], Q0 + v * src * bench.dt, rtol=0, atol=1e-9)


def test_after_a_pause_sp_predicts_over_the_time_it_did_not_look(bench: SpBench) -> None:
    """A window [0, 299] (the start-up transient dies in it), then SP again from tick 400 on: the readings
    of a constant-velocity motion (exact) agree with the prediction over the 101 periods not processed,
    are accepted, and the estimate stays on the motion (1e-9 rad/s)."""
    v = np.array([0.6, -0.5, 0.4, 0.3, -0.6, 0.2])  # [rad/s]: 101 ms move θ by up to 0.06 rad
    bench.request(start_tick=0, end_tick=299)
    for _ in range(310):
        bench.step(*ramp(bench, v))
    bench.request(start_tick=400, end_tick=-1)
    for _ in range(120):
        if bench.step(*ramp(bench, v)):
            value = bench.joint_value
            assert not value["reject_flags"].any() and not value["fault"], int(value["src_tick"])
            np.testing.assert_allclose(value["qd"], v, rtol=0, atol=1e-9)


# ---- the wrist window ---------------------------------------------------------------------------------
def test_the_wrist_window_sets_the_length_of_the_temporal_integration(bench: SpBench) -> None:
    """sp.wrist's wrench is the mean of the last ``window`` wrenches R_w (W - W₀) (numpy, 1e-12
    relative): the configured 8, then 3 from the tick after the request, then 1 (no integration)."""
    rng = np.random.default_rng(3)
    wrenches: list[np.ndarray] = []

    def run(ticks: int, window: int, settled_after: int) -> None:
        for i in range(ticks):
            # readings of a load (consistent across the gauges: SP's comparator passes them)
            W = bench.W0 + np.linalg.pinv(bench.R_w) @ rng.normal(scale=50.0, size=6)
            assert bench.step(Q0, np.zeros(6), W)
            wrenches.append(bench.R_w @ (W - bench.W0))
            value = bench.wrist_value
            assert int(value["window"]) == window and value["valid"]
            if i >= settled_after:
                expected = np.mean(wrenches[-window:], axis=0)
                np.testing.assert_allclose(value["wrench"], expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())

    assert bench.cfg["sp"]["wrist"]["window"] == 8
    run(20, 8, 8)
    bench.request(wrist_window=3)
    run(20, 3, 3)
    bench.request(wrist_window=1)
    run(5, 1, 0)


@pytest.mark.parametrize("window", [0, -4])
def test_a_wrist_window_below_one_is_taken_as_one(bench: SpBench, window: int) -> None:
    """sp_node clamps it (``max(1, wrist_window)``): the wrench of each reading, unintegrated."""
    bench.still(5)
    bench.request(wrist_window=window)
    W = bench.W0 + np.linalg.pinv(bench.R_w) @ np.linspace(-20.0, 30.0, 6)  # a load's readings
    bench.step(Q0, np.zeros(6), W)
    assert int(bench.wrist_value["window"]) == 1
    np.testing.assert_allclose(bench.wrist_value["wrench"], bench.R_w @ (W - bench.W0), rtol=1e-12, atol=1e-12)


# ---- filter and comparator parameters ------------------------------------------------------------------
def test_new_filter_parameters_take_effect_at_the_tick_after_the_request(bench: SpBench) -> None:
    """Quantised counts and noisy velocity readings: filtered (θ ≠ θ_raw) up to the request's tick, the
    readings themselves (filter ``none``, to 2e-15) from the next one on; then a tighter jump threshold
    rejects from the tick after its request a step it accepted before."""
    rng = np.random.default_rng(8)
    v = np.array([0.5, -0.3, 0.2, 0.4, -0.2, 0.1])
    hist = bench.ns.gds.ring_reader("hist.sp", start="now")
    buf = hist.new_buffer(16)

    def noisy_step() -> np.ndarray:
        q, qd = ramp(bench, v)
        assert bench.step(q, qd + 0.004 * rng.standard_normal(6), quantise=True)
        count, _ = hist.read_new(buf)
        return buf[count - 1]

    for _ in range(50):
        sample = noisy_step()
    assert np.abs(sample["q"] - sample["q_raw"]).max() > 1e-9  # the Kalman filter at work
    bench.request(filter_kind=0)
    for _ in range(5):
        sample = noisy_step()
        np.testing.assert_allclose(sample["q"], sample["q_raw"], rtol=0, atol=2e-15)
    # The jump threshold: 0.05 (configured) → 0.02, requested at the tick of a 0.03 rad step.
    q = bench.joint_value["q"] + 0.03
    assert bench.step(q, np.zeros(6)) and bench.joint_value["valid"].all()
    bench.request(filter_kind=0, max_jump_rad=0.02)
    assert bench.step(q + 0.03, np.zeros(6))
    assert (bench.joint_value["reject_flags"] == REJECT_JUMP).all()
    assert bench.step(q + 0.01, np.zeros(6)) and bench.joint_value["valid"].all()


def test_nasrem_set_sp_is_answered_once_sp_applied_it() -> None:
    """``nasrem set sp.filter.kind=none`` and ``sp.wrist.window=3`` through ``cmd.request``: the
    coordinator (every 10 ticks) validates and sends the request at its tick k, SP (which ran before it
    at k) applies it at k + 1 and says so on sp.ack, and the coordinator answers on wm.ack at its next
    tick with SP's status (§2); a value outside the configured range is refused at once and changes
    nothing."""
    b = SpBench(with_coordinator=True)
    try:
        ack = b.ack.new_value()
        sp_ack = b.ns.gds.reader("sp.ack")
        sp_ack_value = sp_ack.new_value()
        rng = np.random.default_rng(2)
        v = np.array([0.5, -0.3, 0.2, 0.4, -0.2, 0.1])

        def step() -> None:
            q, qd = ramp(b, v)
            assert b.step(q, qd + 0.004 * rng.standard_normal(6), quantise=True)

        def until_answered(rid: int) -> tuple[Status, str]:
            for _ in range(30):
                step()
                meta = b.ack.read(ack)
                if meta.seq and int(ack["request_id"]) == rid:
                    assert int(ack["tick"]) == b.tick and b.ns.last_order == ["sp", "coordinator"]
                    return Status(meta.status), ack["message"].item().decode()
            raise AssertionError(f"request {rid} not answered")

        for _ in range(25):
            step()
        status, message = until_answered(send_request(b.cli, "sp.filter.kind", "none"))
        sp_ack.read(sp_ack_value)
        applied_at = int(sp_ack_value["tick"])
        assert status == Status.OK and f"applied by SP at tick {applied_at}" in message, message
        assert int(sp_ack_value["status"]) == Status.OK and b.tick - 10 < applied_at < b.tick  # k + 1 < k + 10
        assert b.node.joints.params.kind == "none"  # applied before the answer
        np.testing.assert_allclose(b.joint_value["q"], b.node.joints.q_raw, rtol=0, atol=2e-15)
        status, _ = until_answered(send_request(b.cli, "sp.wrist.window", "3"))
        assert status == Status.OK and int(b.wrist_value["window"]) == 3
        status, message = until_answered(send_request(b.cli, "sp.wrist.window", "0"))
        assert status == Status.ERROR and "sp.wrist.window" in message
        for _ in range(12):
            step()
            assert int(b.wrist_value["window"]) == 3
    finally:
        b.close()


def test_sp_refuses_a_request_it_cannot_apply_and_says_why_on_sp_ack(bench: SpBench) -> None:
    bench.still(3)
    bench.request(accel_std_rad_s2=np.nan)
    bench.still(1)
    ack = bench.ns.gds.reader("sp.ack")
    v = ack.new_value()
    meta = ack.read(v)
    assert meta.status == Status.ERROR and int(v["request_id"]) == bench.request_id
    assert b"out of range" in v["message"].item() and int(v["tick"]) == bench.tick
    assert math.isfinite(bench.node.joints.params.accel_std_rad_s2)  # the request in force stays
    bench.request(rate_divider=2)
    bench.still(1)
    assert ack.read(v).status == Status.OK and b"every 2" in v["message"].item()


def test_a_set_sp_never_acknowledges_is_refused_after_the_timeout() -> None:
    """The coordinator alone (no SP on the segment): the set is answered ERROR after SP_ACK_TIMEOUT_S."""
    cfg = load_config(PUMA)
    with InProcessNodeSet(cfg, "lockstep", names=("coordinator",)) as ns:
        cli = GlobalDataSystem.attach(ns.gds.name, ns.layout, "l2")
        try:
            ack = ns.gds.reader("wm.ack")
            v = ack.new_value()
            rid = send_request(cli, "sp.filter.kind", "none")
            for k in range(1200):
                ns.step(k)
                if ack.read(v).seq and int(v["request_id"]) == rid:
                    break
            assert int(v["request_id"]) == rid and int(v["status"]) == Status.ERROR
            assert b"did not acknowledge" in v["message"].item()
            assert SP_ACK_TIMEOUT_S * 1000 <= int(v["tick"]) <= SP_ACK_TIMEOUT_S * 1000 + 10
        finally:
            cli.close()


def test_start_end_and_update_rate_come_from_the_config() -> None:
    req = np.zeros((), dtype=record_dtypes(6)["wm.sp_request"])
    cfg = load_config(PUMA, ["sp.request.start_s=0.5", "sp.request.end_s=2", "sp.request.rate_divider=4"])
    sp_request_from_config(req, run_sections(cfg).sp, 1000.0, 2)
    assert (int(req["start_tick"]), int(req["end_tick"]), int(req["rate_divider"])) == (500, 2000, 4)
    sp_request_from_config(req, run_sections(load_config(PUMA)).sp, 1000.0, 2)
    assert (int(req["start_tick"]), int(req["end_tick"]), int(req["rate_divider"])) == (0, -1, 1)


@pytest.mark.parametrize("field", ["position_std_rad", "velocity_std_rad_s", "accel_std_rad_s2", "max_jump_rad"])
def test_a_request_with_a_non_finite_number_is_refused(field: str) -> None:
    req = np.zeros((), dtype=record_dtypes(6)["wm.sp_request"])
    sp_request_from_config(req, run_sections(load_config(PUMA)).sp, 1000.0, 2)
    req[field] = np.nan
    refused = False
    try:
        filter_parameters_from_request(req)
    except ValueError:
        refused = True
    assert refused, f"{field} = NaN accepted"
