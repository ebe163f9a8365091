"""World Modeling changes SP's filter from TD's feedback (TN 1258 §2.1, ``sp.retune``).

Three levels: the decision itself on made-up records (still after ``still_after_s``, back at once on
a moving plan or a moving arm); the real coordinator and SP stepped in this process with the test as
the arm and as TD (the request, its origin, SP's acknowledgement, the run-time keys); and the whole
node set of ``configs/puma.yaml`` in one process, with and without the retune, over its first dwell
and the start of its first segment (less noise at rest, the same tracking in motion).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.config.sections import RetuneConfig, run_sections
from nasrem.description.robot_description import RobotDescription
from nasrem.errors import ConfigError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.records import record_dtypes
from nasrem.interfaces.vocabulary import REQUEST_FROM_CONFIG, REQUEST_FROM_FEEDBACK, REQUEST_FROM_SET
from nasrem.requests import send_request
from nasrem.wm.sp_retune import FilterRetune, plan_still

PUMA = Path(__file__).resolve().parents[1] / "configs" / "puma.yaml"
RETUNE = ["sp.retune.enabled=true", "clock=lockstep"]
DTYPES = record_dtypes(6)


def _records() -> tuple[Any, Any]:
    setpoint = np.zeros((), dtype=DTYPES["td.setpoint"])
    setpoint["plan_rate"] = 1.0
    return setpoint, np.zeros((), dtype=DTYPES["sp.joint_state"])


def test_the_quiet_filter_is_wanted_after_the_plan_and_the_arm_rested_for_still_after_s() -> None:
    retune = FilterRetune(RetuneConfig(True, 2.0, 0.05, 0.02), 1000.0)
    setpoint, joints = _records()
    assert [retune.update(k, setpoint, joints) for k in (0, 49, 50, 60)] == [False, False, True, True]
    # A plan term that moves (any of them: a quintic starts with jerk alone) ends it at once ...
    setpoint["jerk_d"][2] = 60.0
    assert not plan_still(setpoint) and not retune.update(61, setpoint, joints)
    setpoint["jerk_d"][2] = 0.0
    assert not retune.update(100, setpoint, joints) and retune.update(150, setpoint, joints)
    # ... as does an arm that moves while the plan is still (a push, a contact) ...
    joints["qd"][4] = -0.021
    assert not retune.update(151, setpoint, joints)
    joints["qd"][4] = 0.0
    # ... and a held plan (rate 0) is still, whatever its terms say.
    setpoint["qd_d"][0], setpoint["plan_rate"] = 0.5, 0.0
    assert plan_still(setpoint) and not retune.update(160, setpoint, joints) and retune.update(210, setpoint, joints)
    setpoint["plan_rate"] = 1.0
    assert not retune.update(211, setpoint, joints)


class RetuneBench:
    """SP and the coordinator stepped in this process; the test is the arm (hw.sensors, at rest or
    moving at a chosen speed) and TD (td.setpoint: still or moving)."""

    def __init__(self, overrides: list[str]) -> None:
        self.cfg = load_config(PUMA, overrides)
        self.ns = InProcessNodeSet(self.cfg, "lockstep", names=("sp", "coordinator"))
        self.sp = next(node for spec, node, _ in self.ns.nodes if spec.name == "sp")
        self.arm = GlobalDataSystem.attach(self.ns.gds.name, self.ns.layout, "arm")
        self.td = GlobalDataSystem.attach(self.ns.gds.name, self.ns.layout, "executor")
        self.cli = GlobalDataSystem.attach(self.ns.gds.name, self.ns.layout, "l2")
        self.hw, self.setpoint = self.arm.writer("hw.sensors"), self.td.writer("td.setpoint")
        self.setpoint.value["plan_rate"] = 1.0
        self.request, self.sp_ack, self.ack = (self.ns.gds.reader(r) for r in ("wm.sp_request", "sp.ack", "wm.ack"))
        self.values = {r: r.new_value() for r in (self.request, self.sp_ack, self.ack)}
        self.q = np.array([0.1, -0.2, 0.3, 0.2, -0.3, 0.4])
        desc = RobotDescription.load(self.cfg["robot"])  # θ = 2π counts / (cpr G), the encoders' sheet
        self.counts_per_rad = (
            np.array([lk.motor.gear_ratio for lk in desc.links]) * desc.sensors.encoders.counts_per_rev / (2 * np.pi)
        )
        self.tick = -1

    def close(self) -> None:
        for g in (self.arm, self.td, self.cli):
            g.close()
        self.ns.close()

    def step(self, ticks: int = 1, speed: float = 0.0, plan_speed: float = 0.0) -> None:
        """``ticks`` servo ticks with every joint at ``speed`` [rad/s] and the plan at ``plan_speed``."""
        for _ in range(ticks):
            self.tick += 1
            k = self.tick
            self.q += speed * 1e-3
            v = self.hw.value
            v["tick"], v["sim_time_ns"], v["t_sample_ns"] = k, k * self.ns.base_ns, k * self.ns.base_ns
            v["counts"][:] = self.q * self.counts_per_rad
            v["qd"][:] = speed
            self.hw.publish(k, Status.OK)
            self.setpoint.value["tick"] = k
            self.setpoint.value["qd_d"][:] = plan_speed
            self.setpoint.publish(k, Status.OK)
            self.ns.step(k)

    def read(self, reader: Any) -> Any:
        reader.read(self.values[reader])
        return self.values[reader]

    def answer(self, rid: int) -> tuple[int, str]:
        for _ in range(40):
            self.step()
            a = self.read(self.ack)
            if int(a["request_id"]) == rid:
                return int(a["status"]), a["message"].item().decode()
        raise AssertionError(f"request {rid} not answered")

    @property
    def accel_std(self) -> float:
        return self.sp.joints.params.accel_std_rad_s2


def test_td_feedback_switches_sp_to_the_quiet_filter_at_rest_and_back_when_either_moves() -> None:
    b = RetuneBench(RETUNE)
    try:
        configured = b.cfg["sp"]["filter"]["accel_std_rad_s2"]
        b.step(40)
        assert b.accel_std == configured and int(b.read(b.request)["origin"]) == REQUEST_FROM_CONFIG
        b.step(30)  # 50 ms still, then the coordinator's next tick (every 10), then SP's next
        req = b.read(b.request)
        assert int(req["origin"]) == REQUEST_FROM_FEEDBACK and float(req["accel_std_rad_s2"]) == 2.0
        assert b.accel_std == 2.0
        ack = b.read(b.sp_ack)
        assert int(ack["request_id"]) == int(req["request_id"]) and int(ack["status"]) == Status.OK
        # A push: the arm moves while the plan is still; the configured filter within a coordinator period.
        b.step(11, speed=0.05)
        assert b.accel_std == configured and int(b.read(b.request)["origin"]) == REQUEST_FROM_FEEDBACK
        b.step(70)
        assert b.accel_std == 2.0
        b.step(11, plan_speed=0.3)  # the plan moves again
        assert b.accel_std == configured
        assert list(b.read(b.request)["sent"]) == [1, 0, 4]
    finally:
        b.close()


def test_the_retune_keys_are_set_by_world_modeling_and_enabled_is_fixed_for_a_run() -> None:
    b = RetuneBench(RETUNE)
    try:
        status, message = b.answer(send_request(b.cli, "sp.retune.enabled", "false"))
        assert status == Status.ERROR and "fixed for a run" in message
        status, message = b.answer(send_request(b.cli, "sp.retune.still_after_s", "0.2"))
        assert status == Status.OK and "applied by World Modeling" in message
        b.step(150)
        assert b.accel_std != 2.0  # still for 150 ms < 200 ms
        b.step(70)
        assert b.accel_std == 2.0
        # A set of SP's own filter while quiet: SP gets the new configured filter, then the quiet one again.
        rid = send_request(b.cli, "sp.filter.velocity_std_rad_s", "0.003")
        status, message = b.answer(rid)
        assert status == Status.OK and "applied by SP" in message
        assert int(b.read(b.request)["sent"][REQUEST_FROM_SET]) == 1
        b.step(30)
        assert b.accel_std == 2.0 and b.sp.joints.params.velocity_std_rad_s == 0.003
        status, message = b.answer(send_request(b.cli, "sp.retune.still_accel_std_rad_s2", "0"))
        assert status == Status.ERROR and "sp.retune.still_accel_std_rad_s2" in message
    finally:
        b.close()


def test_without_the_retune_the_coordinator_reads_no_feedback_and_sends_one_request() -> None:
    cfg = load_config(PUMA, ["clock=lockstep"])
    assert not run_sections(cfg).sp.retune.enabled
    with InProcessNodeSet(cfg, "lockstep") as ns:
        coordinator = next(spec for spec, _, _ in ns.nodes if spec.name == "coordinator")
        assert coordinator.ports is not None
        assert {i.record for i in coordinator.ports.inputs}.isdisjoint({"td.setpoint", "sp.joint_state"})
        for k in range(700):
            ns.step(k)
        req = ns.gds.reader("wm.sp_request")
        v = req.new_value()
        req.read(v)
        assert list(v["sent"]) == [1, 0, 0]


def _dwell_and_start(overrides: list[str]) -> dict[str, np.ndarray]:
    """configs/puma.yaml's node set in one process for its first 0.8 s: the 0.5 s dwell at the first
    waypoint, then the start of the first segment. Per tick: SP's velocity estimate, the arm's true
    velocity and position, the set point and the torque."""
    cfg = load_config(PUMA, ["clock=lockstep", *overrides])
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("qd", "qd_true", "q_true", "q_d", "tau")}
    with InProcessNodeSet(cfg, "lockstep") as ns:
        readers = {r: ns.gds.reader(r) for r in ("sp.joint_state", "hw.sensors", "td.setpoint", "td.command")}
        values = {r: reader.new_value() for r, reader in readers.items()}
        for k in range(800):
            ns.step(k)
            for r, reader in readers.items():
                reader.read(values[r])
            rows["qd"].append(values["sp.joint_state"]["qd"].copy())
            rows["qd_true"].append(values["hw.sensors"]["qd_true"].copy())
            rows["q_true"].append(values["hw.sensors"]["q_true"].copy())
            rows["q_d"].append(values["td.setpoint"]["q_d"].copy())
            rows["tau"].append(values["td.command"]["tau"].copy())
    return {k: np.array(v) for k, v in rows.items()}


@pytest.mark.slow
def test_on_the_puma_the_retune_quiets_the_velocity_and_torque_at_rest_and_tracks_the_same() -> None:
    """Measured (this test's runs): over the dwell's last 0.4 s the velocity estimate's error falls to
    0.15-0.45 of the run without per joint (joint 1: 0.81 to 0.15 mrad/s), the torque's cycle-to-cycle
    change to 0.14-0.43 (joint 1: 0.21 to 0.033 N m); the motion after it tracks as well (0.2 % better)."""
    off, on = _dwell_and_start([]), _dwell_and_start(["sp.retune.enabled=true"])
    rest, moving = slice(100, 500), slice(500, 800)

    def rms(x: np.ndarray) -> np.ndarray:
        return np.sqrt(np.mean(x**2, axis=0))

    v_off, v_on = rms((off["qd"] - off["qd_true"])[rest]), rms((on["qd"] - on["qd_true"])[rest])
    assert np.all(v_on < 0.7 * v_off) and np.max(v_on / v_off) < 0.7 and np.mean(v_on / v_off) < 0.4, v_on / v_off
    chatter_off, chatter_on = rms(np.diff(off["tau"][rest], axis=0)), rms(np.diff(on["tau"][rest], axis=0))
    assert np.all(chatter_on < 0.6 * chatter_off) and np.all(chatter_on[:2] < 0.25 * chatter_off[:2]), (
        chatter_on / chatter_off
    )
    e_off = rms((off["q_d"] - off["q_true"])[moving]).max()
    e_on = rms((on["q_d"] - on["q_true"])[moving]).max()
    assert e_on <= 1.02 * e_off, (e_on, e_off)


def test_the_retune_values_are_checked_like_any_key() -> None:
    with pytest.raises(ConfigError, match=r"sp\.retune\.still_after_s"):
        load_config(PUMA, ["sp.retune.still_after_s=-1"])
    with pytest.raises(ConfigError, match=r"sp\.retune\.max_rest_speed_rad_s"):
        load_config(PUMA, ["sp.retune.max_rest_speed_rad_s=0"])


@pytest.mark.slow
def test_a_run_with_the_retune_says_how_many_requests_came_from_tds_feedback() -> None:
    import subprocess
    import sys

    args = ["run", str(PUMA), "--lockstep", "--duration", "0.6", "--rerun", "off", "--quiet"]
    out = subprocess.run(
        [sys.executable, "-m", "nasrem", *args, "--set", "sp.retune.enabled=true"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=PUMA.parents[1],
    )
    assert out.returncode == 0, out.stderr
    assert "SP requests (§2.1): 1 from the config, 0 from nasrem set, 2 from TD's feedback" in out.stdout
