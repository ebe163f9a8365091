"""A remote input device (``nasrem teleop zenoh:<endpoint>``, ``operator.input: remote``): the bridge is
the one writer of ``op.device``, one client at a time; when the client's liveliness token vanishes (or it
falls silent) the device is held: the set point stays where it is at zero rate, and the device is free.

First the operator's hold and clutch on the real nodes stepped in this process (lockstep, the device
written as the bridge at fixed ticks: deterministic), then the bridge's device rules against a fake
clock, then two processes on loopback standing in for two hosts: the run with its bridge, and
``nasrem teleop zenoh:...`` driven through a pseudo-terminal and killed with SIGKILL.
"""

from __future__ import annotations

import os
import pty
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from test_bridge import CONNECT, bridged_run, free_port, remote
from test_operator import stepped_with_request

from nasrem.bridge.device import RemoteDevice
from nasrem.config import load_config
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.nodeset import build_node_layout
from nasrem.td.td_node import ServoTaskDecompositionNode

ROOT = Path(__file__).resolve().parents[1]
TELEOP = ROOT / "configs" / "puma_teleop.yaml"
REMOTE = ["operator.input=remote"]


# ---- what "hold" is, at given ticks ---------------------------------------------------------------------------
def test_a_remote_device_is_written_by_the_bridge_and_a_local_teleop_by_teleop() -> None:
    assert build_node_layout(load_config(TELEOP, REMOTE)).record("op.device").writer == "bridge"
    assert build_node_layout(load_config(TELEOP, ["operator.input=keyboard"])).record("op.device").writer == "teleop"


#: device values written as the bridge: tick -> (x offset [m], engaged). A 10 cm move along x at 300; held
#: mid-move at 500 (the set point near its 0.25 m/s); engaged again at 1500, the offsets from zero there (the
#: bridge re-bases them: clutched, nothing moves), then 2 cm at 1700.
DEVICE = {300: (0.1, True), 500: (0.1, False), 1500: (0.0, True), 1700: (0.02, True)}


def _device_run(ticks: int) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """op.setpoint's x_0 and ẋ_0 per tick, the executor's saturated cycles, the tool's last speeds."""
    cfg = load_config(TELEOP, REMOTE)
    cfg["clock"] = "lockstep"
    with InProcessNodeSet(cfg, "lockstep") as ns:
        bridge = GlobalDataSystem.attach(ns.gds.name, ns.layout, "bridge")
        device = bridge.writer("op.device")
        setpoint = ns.gds.reader("op.setpoint")
        sp = setpoint.new_value()
        ex = next(n for s, n, _ in ns.nodes if s.name == "executor")
        assert isinstance(ex, ServoTaskDecompositionNode)
        x0, xd0 = np.zeros((ticks, 3)), np.zeros((ticks, 3))
        try:
            for k in range(ticks):
                if k in DEVICE:
                    x, engaged = DEVICE[k]
                    device.value["seq"] = k
                    device.value["offset"][:] = [x, 0, 0, 0, 0, 0]
                    device.value["engaged"] = engaged
                    device.publish(k, Status.OK)
                ns.step(k)
                setpoint.read(sp)
                x0[k], xd0[k] = sp["T_0"][:3, 3], sp["xd_0"][:3]
            servo = ns.gds.ring_reader("hist.servo", start="oldest")
            buf = servo.new_buffer(ticks + 16)
            n, _ = servo.read_new(buf)
            last = buf[:n][-50:]
        finally:
            bridge.close()
        tool_speed = np.linalg.norm(np.diff(last["x"], axis=0), axis=1) * cfg["servo"]["rate_hz"]
        return x0, xd0, ex.executor.saturation_cycles, tool_speed


def test_a_disengaged_device_holds_the_set_point_where_it_is_and_engages_again_clutched() -> None:
    x0, xd0, saturated, tool_speed = _device_run(2600)
    start = x0[299].copy()
    speed_before = np.linalg.norm(xd0[499])
    assert speed_before > 0.2, speed_before  # held mid-move, near operator.max_speed (0.25 m/s)
    # The operator (every 10 ticks) takes the hold at its cycle of tick 500: its set point of 490 is the
    # last that moved; from 500 on the set point stays there, at zero rate (no step in position).
    moving = np.flatnonzero(np.any(np.diff(x0[:1500], axis=0) != 0.0, axis=1)) + 1
    held_at = int(moving[-1])
    assert held_at == 490, held_at
    np.testing.assert_array_equal(x0[held_at:1500], np.broadcast_to(x0[held_at], (1500 - held_at, 3)))
    np.testing.assert_array_equal(xd0[500:1500], 0.0)
    held = x0[held_at]
    assert 0.02 < held[0] - start[0] < 0.09  # stopped short of the 10 cm target, where it was
    # Engaged again: clutched, nothing moves; 2 cm moves it by 2 cm from where it was held.
    np.testing.assert_array_equal(x0[1500:1700], np.broadcast_to(held, (200, 3)))
    np.testing.assert_allclose(x0[-1], held + np.array([0.02, 0, 0]), atol=1e-12)
    assert saturated == 0  # the rate's stop at the hold asks no saturated torque
    assert tool_speed.max() < 1e-3, tool_speed.max()  # the arm came to rest on the set point


def test_operator_input_cannot_move_to_or_from_remote_while_running() -> None:
    """op.device's writer is the layout's, fixed at the start: the change is refused by the operator."""
    cfg = load_config(TELEOP, REMOTE)
    cfg["clock"] = "lockstep"
    _, answer = stepped_with_request(cfg, 30, "operator.input", "keyboard", at_tick=5, ack="op.ack")
    assert answer is not None and answer[1] == Status.ERROR, answer
    assert answer[2].startswith("operator.input: remote -> keyboard changes op.device's writer"), answer


# ---- the bridge's rules: one client, token loss, silence ------------------------------------------------------
class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_the_bridge_lets_one_client_hold_the_device_and_holds_it_when_the_client_goes_or_falls_silent() -> None:
    layout = build_node_layout(load_config(TELEOP, REMOTE))
    owner = GlobalDataSystem.create(layout)
    bridge = GlobalDataSystem.attach_any(owner.name, process="bridge")
    try:
        clock, log = FakeClock(), []
        dev = RemoteDevice(bridge, timeout_s=0.25, log=log.append, clock=clock)
        assert dev.refusal is None
        r = owner.reader("op.device")
        v = r.new_value()

        def sample(client: str, seq: int, x: float) -> dict:
            return {"client": client, "seq": seq, "offset": [x, 0, 0, 0, 0, 0], "press_n": 5.0, "engaged": True}

        assert dev.take("alice") == ("ok", "the input device is alice's")
        assert dev.take("bob") == ("rejected", "busy: the input device is held by alice (zenoh)")
        dev.on_sample(sample("bob", 1, 0.5))  # not the holder's: nothing written
        assert r.seq() == 0
        dev.on_sample(sample("alice", 1, 0.01))  # the engagement: offsets from zero there
        assert r.read(v).seq and v["engaged"] and v["offset"][0] == 0.0 and v["press_n"] == 5.0
        dev.on_sample(sample("alice", 2, 0.03))
        seq = r.seq()
        assert r.read(v).seq and v["engaged"] and v["offset"][0] == pytest.approx(0.02)
        clock.t += 0.2
        dev.on_sample(sample("alice", 2, 0.03))  # a heartbeat: nothing new written
        dev.check()
        assert r.seq() == seq
        clock.t += 0.26  # silent past bridge.device_timeout_s: held, press 0, still alice's
        dev.check()
        r.read(v)
        assert not v["engaged"] and v["press_n"] == 0.0 and v["offset"][0] == pytest.approx(0.02)
        assert dev.holder == "alice" and dev.take("bob")[0] == "rejected"
        dev.on_sample(sample("alice", 2, 0.05))  # heard again: engaged, from zero there (the operator clutches)
        assert r.read(v).seq and v["engaged"] and v["offset"][0] == 0.0
        dev.on_client_gone("alice")  # the liveliness token vanished: held, and free
        r.read(v)
        assert not v["engaged"] and dev.holder is None and dev.holds == 2
        assert dev.take("bob")[0] == "ok"
        assert log[-1] == "bridge: bob holds the remote input device"
        dev.on_sample(sample("bob", 7, 0.0))
        # A second bridge on the run (another process) serves it, but not its device: one writer.
        second = subprocess.run(
            [sys.executable, "-c", "import sys\nfrom nasrem.bridge.device import RemoteDevice\n"
             "from nasrem.gds.global_data_system import GlobalDataSystem\n"
             "g = GlobalDataSystem.attach_any(sys.argv[1], process='bridge')\n"
             "print(RemoteDevice(g, 0.25, print).take('carol'))", owner.name],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        refused = "('rejected', \"another bridge relays this run's input device ("
        assert second.stdout.strip().startswith(refused), second
        assert f"live writer, pid {os.getpid()}" in second.stdout
        # A bridge that starts (its predecessor killed) and finds the device engaged holds it at once.
        again = RemoteDevice(bridge, timeout_s=0.25, log=log.append, clock=clock)
        r.read(v)
        assert not v["engaged"] and again.holds == 1
        again.close()
        dev.close()
    finally:
        bridge.close()
        owner.close()


def test_a_run_whose_device_is_local_refuses_a_remote_one() -> None:
    layout = build_node_layout(load_config(TELEOP, ["operator.input=keyboard"]))
    owner = GlobalDataSystem.create(layout)
    bridge = GlobalDataSystem.attach_any(owner.name, process="bridge")
    try:
        dev = RemoteDevice(bridge, timeout_s=0.25, log=lambda m: None)
        status, message = dev.take("alice")
        assert status == "rejected" and "operator.input: remote" in message and "written by teleop" in message
        dev.close()
    finally:
        bridge.close()
        owner.close()


@pytest.mark.parametrize(
    ("extra", "says"),
    [([], "stdin is not one: run it in a terminal"), (["--segment", "nasrem_x"], "not both")],
)
def test_remote_teleop_mistakes_exit_2_with_one_line(extra: list[str], says: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "nasrem", "teleop", "zenoh:tcp/127.0.0.1:1", *extra],
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("nasrem: error: ") and line.endswith(says), line


# ---- two processes on loopback: the run with its bridge, and nasrem teleop zenoh:... -----------------------------
#: The set point's speed limit in these runs [m/s]: slow, so that the device is still moving when it is killed.
SLOW = "operator.max_speed=[0.02, 0.5]"


def _wait_for_bridge(port: int, run: subprocess.Popen, timeout_s: float = 120.0) -> str:
    """The run's segment once its bridge listens on ``port`` (a liveness bound, not a speed one)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert run.poll() is None, run.stdout.read() if run.stdout else run.returncode
        names = [n for n in os.listdir("/dev/shm") if n.startswith(f"nasrem_{run.pid}_")]
        if names:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    return names[0]
        time.sleep(0.1)
    raise AssertionError("the run's bridge never listened")


@contextmanager
def teleop_terminal(port: int, name: str) -> Iterator[tuple[subprocess.Popen[str], int]]:
    """``nasrem teleop zenoh:tcp/127.0.0.1:<port>`` on a pseudo-terminal: the process and the terminal's
    side to type keys into."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "nasrem", "teleop", f"zenoh:tcp/127.0.0.1:{port}", "--name", name, "--step", "0.01"],
        cwd=ROOT,
        stdin=slave,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    os.close(slave)
    try:
        yield proc, master
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        os.close(master)


def _held_line(proc: subprocess.Popen[str]) -> str:
    """The client's word that it holds the device (after the keys' help): printed once the terminal
    reads keys one by one, so keys typed after it are not discarded by the switch."""
    assert proc.stderr is not None
    while line := proc.stderr.readline():
        if line.startswith("nasrem"):
            return line.strip()
    return ""


class Servo:
    """hist.servo of the run as it goes (read from this process: the run's host), every sample kept."""

    def __init__(self, gds: GlobalDataSystem) -> None:
        self.ring = gds.ring_reader("hist.servo", start="oldest")
        self.buf = self.ring.new_buffer(1 << 15)
        self.parts: list[np.ndarray] = []

    def poll(self) -> np.ndarray:
        n, lost = self.ring.read_new(self.buf)
        assert lost == 0
        if n:
            self.parts.append(self.buf[:n].copy())
        return self.parts[-1] if self.parts else self.buf[:0]

    def all(self) -> np.ndarray:
        self.poll()
        return np.concatenate(self.parts)


def _device(gds: GlobalDataSystem) -> tuple[np.ndarray, int, int]:
    r = gds.reader("op.device")
    v = r.new_value()
    meta = r.read(v)
    return v.copy(), int(meta.cycle), int(meta.t_ns)


SECOND_DEVICE = (
    CONNECT
    + """
arm = connect(name="second-hand")
with arm.input_device() as dev:
    print("took", flush=True)
    dev.send(1, [0.0, -0.01, 0.0, 0.0, 0.0, 0.0], 0.0)   # 1 cm along -y, from where the hold left it
    time.sleep(float(sys.argv[1]))
print("released", flush=True)
"""
)


@pytest.mark.slow
def test_a_remote_teleop_moves_the_set_point_and_killed_it_holds_within_100_ms_and_frees_the_device() -> None:
    """The remote teleop client moves the tool's set point; a second one is refused while it holds the
    device; SIGKILLed mid-move, its token vanishes and the bridge holds: the set point stops changing
    from the operator's next sample (measured in the run's ticks from the bridge's hold, simulated time),
    and the wall time from the kill to the bridge's hold is reported. The run stays healthy, nothing
    saturates, another client takes the device and moves the set point from where it was held."""
    port = free_port()
    sets = ("operator.input=remote", "bridge.commands=true", SLOW)
    with bridged_run(port, *sets, config=TELEOP) as run:
        segment = _wait_for_bridge(port, run)
        gds = GlobalDataSystem.attach_any(segment)
        try:
            servo = Servo(gds)
            with teleop_terminal(port, "hand") as (hand, keys):
                assert _held_line(hand).startswith("nasrem teleop: hand holds the input device of run")
                start = servo.poll()[-1]["x_d"].copy()
                # A second teleop is refused while "hand" holds the device: the bridge's reason, exit 2.
                with teleop_terminal(port, "other") as (other, _):
                    assert other.wait(120) == 2
                    assert other.stderr is not None
                    assert other.stderr.read().strip().splitlines()[-1] == (
                        "nasrem: error: the bridge refused the input device: rejected: busy: the input device is "
                        "held by hand (zenoh)"
                    )
                os.write(keys, b"wwwww")  # 5 cm along +x, at 2 cm/s
                deadline = time.monotonic() + 120
                while time.monotonic() < deadline and servo.poll()[-1]["x_d"][0] - start[0] < 0.01:
                    time.sleep(0.01)
                t_kill = time.monotonic_ns()
                hand.send_signal(signal.SIGKILL)
                hand.wait()
                deadline = time.monotonic() + 60
                while time.monotonic() < deadline and _device(gds)[0]["engaged"]:
                    time.sleep(0.001)
                value, hold_tick, t_hold = _device(gds)
                assert not value["engaged"], "the bridge never held the device"
            print(f"SIGKILL to the bridge's hold: {(t_hold - t_kill) / 1e6:.1f} ms (wall)")
            assert t_hold - t_kill < 5e9  # a liveness bound: Zenoh says at once that the socket closed
            while servo.poll()[-1]["tick"] < hold_tick + 300:
                time.sleep(0.01)
            s = servo.all()
            moving = np.flatnonzero(np.any(np.diff(s["x_d"], axis=0) != 0.0, axis=1)) + 1
            last_move = int(s["tick"][moving[-1]])
            # The set point changes at the operator's samples (every 10 ticks); it was still moving at the
            # last one before the hold (1 cm of 5 when killed), and the next one, the first after the
            # bridge's hold, was held: within one operator period of it, 100 ms at most.
            period = round(1000 / 100)  # operator.rate_hz
            held_sample = last_move + period
            print(
                f"the bridge's hold (tick {hold_tick}) to the first held sample of the set point (tick "
                f"{held_sample}): {held_sample - hold_tick} ms (simulated)"
            )
            assert hold_tick - 1 <= held_sample <= hold_tick + 2 * period, (hold_tick, last_move)
            assert not np.diff(s["x_d"][s["tick"] >= last_move], axis=0).any()  # and it stays there
            held = s["x_d"][-1].copy()
            assert 0.01 <= held[0] - start[0] < 0.045
            # Another client takes the freed device; engaged, clutched, it moves the set point by its own 1 cm.
            second = remote(SECOND_DEVICE, port, "2.0")
            assert second.returncode == 0, second.stderr
            assert second.stdout.split() == ["took", "released"]
            s = servo.all()
            np.testing.assert_allclose(s["x_d"][-1], held + np.array([0.0, -0.01, 0.0]), atol=1e-9)
            hw = gds.ring_reader("hist.hw", start="oldest")
            buf = hw.new_buffer(1 << 16)
            n, _ = hw.read_new(buf)
            assert n > 0 and not buf[:n]["saturated"].any()
            assert (s["mode"] == s["mode"][-1]).all() and int(s["hold_reason"].max()) == 0  # no hold of the executor
        finally:
            gds.close()
        assert run.poll() is None  # the run went on
    assert run.returncode == 0, run.stdout.read() if run.stdout else ""


TAKE = (
    CONNECT
    + """
from nasrem.bridge.remote_device import DeviceRefused
arm = connect(name="third-hand")
try:
    arm.input_device().close()
    print("taken")
except DeviceRefused as exc:
    print(exc)
"""
)


@pytest.mark.slow
def test_a_silent_client_is_held_after_the_device_timeout_and_engages_again_clutched() -> None:
    """A client that stops (SIGSTOP: its session and token stay, as on a network that dropped without a
    word) is held once bridge.device_timeout_s passes without a sample, and keeps the device; heard
    again (SIGCONT), it engages again, clutched: the set point does not move until a key does."""
    port = free_port()
    with bridged_run(port, "operator.input=remote", "bridge.commands=true", SLOW, config=TELEOP) as run:
        gds = GlobalDataSystem.attach_any(_wait_for_bridge(port, run))
        try:
            servo = Servo(gds)
            with teleop_terminal(port, "hand") as (hand, keys):
                assert _held_line(hand).startswith("nasrem teleop: hand holds the input device")
                start = servo.poll()[-1]["x_d"].copy()
                os.write(keys, b"ww")
                deadline = time.monotonic() + 120
                while time.monotonic() < deadline and servo.poll()[-1]["x_d"][0] - start[0] < 0.005:
                    time.sleep(0.01)
                t_stop = time.monotonic_ns()
                hand.send_signal(signal.SIGSTOP)
                deadline = time.monotonic() + 60
                while time.monotonic() < deadline and _device(gds)[0]["engaged"]:
                    time.sleep(0.005)
                value, hold_tick, t_hold = _device(gds)
                assert not value["engaged"]
                print(f"SIGSTOP to the bridge's hold: {(t_hold - t_stop) / 1e6:.0f} ms (bridge.device_timeout_s 250)")
                # the silence rule, not a token's loss (7-28 ms): its last heartbeat came up to 50 ms (more on a
                # loaded machine) before the stop; the upper bound is a liveness one
                assert 0.1e9 < t_hold - t_stop < 5e9
                taken = remote(TAKE, port)  # its token is still there: the device is still its
                assert taken.stdout.strip().endswith("busy: the input device is held by hand (zenoh)"), taken
                while servo.poll()[-1]["tick"] < hold_tick + 100:
                    time.sleep(0.01)
                held = servo.poll()[-1]["x_d"].copy()
                assert 0.005 <= held[0] - start[0] < 0.02  # stopped short of the 2 cm it was going to
                hand.send_signal(signal.SIGCONT)
                deadline = time.monotonic() + 60
                while time.monotonic() < deadline and not _device(gds)[0]["engaged"]:
                    time.sleep(0.005)
                value, engaged_tick, _ = _device(gds)
                assert value["engaged"] and not value["offset"].any()  # from zero at the engagement
                while servo.poll()[-1]["tick"] < engaged_tick + 300:
                    time.sleep(0.01)
                s = servo.all()
                after = s["x_d"][s["tick"] >= hold_tick + 20]
                np.testing.assert_array_equal(after, np.broadcast_to(held, after.shape))
                os.write(keys, b"a")  # 1 cm along +y, from where it was held
                deadline = time.monotonic() + 120
                while time.monotonic() < deadline and servo.poll()[-1]["x_d"][1] - held[1] < 0.01 - 1e-9:
                    time.sleep(0.01)
                np.testing.assert_allclose(servo.poll()[-1]["x_d"], held + np.array([0.0, 0.01, 0.0]), atol=1e-9)
        finally:
            gds.close()


READ_ONLY_DEVICE = (
    CONNECT
    + """
from nasrem.bridge.remote_device import DeviceRefused
arm = connect()
try:
    arm.input_device()
    print("taken")
except DeviceRefused as exc:
    print(exc)
"""
)


@pytest.mark.slow
def test_a_read_only_bridge_refuses_a_remote_device_and_the_arm_stays() -> None:
    port = free_port()
    with bridged_run(port, "operator.input=remote", config=TELEOP) as run:
        segment = _wait_for_bridge(port, run)
        with teleop_terminal(port, "hand") as (hand, _):
            assert hand.wait(120) == 2
            assert hand.stderr is not None
            err = hand.stderr.read()
            assert "Traceback" not in err
            assert err.strip().splitlines()[-1] == (
                "nasrem: error: the bridge refused the input device: rejected: the bridge is read-only "
                "(bridge.commands: false): commands, sets and a remote input device over Zenoh are refused"
            )
        out = remote(READ_ONLY_DEVICE, port)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip().startswith("the bridge refused the input device: rejected: the bridge is read-only")
        # On the run's host, nasrem teleop is not the device's writer in this run: refused, naming the way.
        master, slave = pty.openpty()
        local = subprocess.run(
            [sys.executable, "-m", "nasrem", "teleop", segment], cwd=ROOT, stdin=slave, capture_output=True, text=True
        )
        os.close(slave)
        os.close(master)
        assert local.returncode == 2 and "Traceback" not in local.stderr
        assert local.stderr.strip() == (
            "nasrem: error: operator.input: this run's input device is remote (op.device is written by its "
            "bridge): drive it with nasrem teleop zenoh:<endpoint> through the run's bridge"
        )
        gds = GlobalDataSystem.attach_any(segment)
        try:
            assert gds.reader("op.device").seq() == 0  # nothing was ever written: the set point stays
        finally:
            gds.close()


pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
