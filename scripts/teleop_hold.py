"""How fast a remote input device is held when its client dies: SIGKILL to ``nasrem teleop zenoh:...``
mid-move, then the bridge's hold on ``op.device`` and the first held sample of the set point.

Two processes on loopback stand in for two hosts: ``nasrem run configs/puma_teleop.yaml --bridge zenoh``
(``operator.input: remote``, real time unless ``--lockstep``) and ``nasrem teleop`` on a pseudo-terminal,
5 key presses of 1 cm at 2 cm/s, killed once the set point has moved 1 cm. This process reads the run's
records and rings on its host: the kill's time, ``op.device``'s write time (the bridge's hold), and the
first ``hist.servo`` sample after the set point's last change, timed by ``hist.hw``'s sample time (in
lockstep that figure is simulated time, so only the kill-to-hold one is wall time).
"""

from __future__ import annotations

import argparse
import os
import pty
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from nasrem.gds.global_data_system import GlobalDataSystem

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def trial(lockstep: bool) -> tuple[float, float, int]:
    """(SIGKILL -> the bridge's hold [ms], SIGKILL -> the first held set point sample [ms], saturated samples)."""
    port = free_port()
    args = [sys.executable, "-m", "nasrem", "run", str(ROOT / "configs" / "puma_teleop.yaml"), "--duration", "120",
            "--rerun", "off", "--quiet", "--bridge", "zenoh", "--set", f"bridge.listen=[tcp/127.0.0.1:{port}]",
            "--set", "operator.input=remote", "--set", "bridge.commands=true",
            "--set", "operator.max_speed=[0.02, 0.5]", "--set", "servo.startup_budget=off"]  # fmt: skip
    if lockstep:
        args.append("--lockstep")
    run = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    master, slave = pty.openpty()
    hand = None
    gds = None
    try:
        deadline = time.monotonic() + 120
        segment = None
        while segment is None:
            if run.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("the run ended before its bridge listened")
            names = [n for n in os.listdir("/dev/shm") if n.startswith(f"nasrem_{run.pid}_")]
            with socket.socket() as probe:
                segment = names[0] if names and probe.connect_ex(("127.0.0.1", port)) == 0 else None
            time.sleep(0.1)
        gds = GlobalDataSystem.attach_any(segment)
        servo = gds.ring_reader("hist.servo", start="oldest")
        buf = servo.new_buffer(1 << 16)
        parts: list[np.ndarray] = []

        def newest() -> np.ndarray:
            n, _ = servo.read_new(buf)
            if n:
                parts.append(buf[:n].copy())
            return parts[-1][-1] if parts else buf[0]

        hand = subprocess.Popen(
            [sys.executable, "-m", "nasrem", "teleop", f"zenoh:tcp/127.0.0.1:{port}", "--name", "hand"],
            cwd=ROOT, stdin=slave, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert hand.stderr is not None
        line = hand.stderr.readline()
        if "holds the input device" not in line:
            raise SystemExit(f"teleop: {line.strip()}")
        start = float(newest()["x_d"][0])
        os.write(master, b"wwwww")
        while float(newest()["x_d"][0]) - start < 0.01:
            if run.poll() is not None or time.monotonic() > deadline + 60:
                raise SystemExit("the set point never moved")
            time.sleep(0.005)
        t_kill = time.monotonic_ns()
        hand.send_signal(signal.SIGKILL)
        hand.wait()
        device = gds.reader("op.device")
        value = device.new_value()
        while device.read(value).seq and value["engaged"]:
            time.sleep(0.0005)
        t_hold = device.read(value).t_ns
        time.sleep(1.0)
        newest()
        s = np.concatenate(parts)
        moving = np.flatnonzero(np.any(np.diff(s["x_d"], axis=0) != 0.0, axis=1)) + 1
        held_tick = int(s["tick"][moving[-1]]) + 10  # the operator's next sample (100 Hz): the held one
        hw = gds.ring_reader("hist.hw", start="oldest")
        hbuf = hw.new_buffer(1 << 16)
        n, _ = hw.read_new(hbuf)
        h = hbuf[:n]
        t_held = int(h["t_sample_ns"][np.searchsorted(h["tick"], held_tick)])
        return (t_hold - t_kill) / 1e6, (t_held - t_kill) / 1e6, int(h["saturated"].sum())
    finally:
        if hand is not None and hand.poll() is None:
            hand.kill()
            hand.wait()
        os.close(master)
        os.close(slave)
        if gds is not None:
            gds.close()
        run.send_signal(signal.SIGINT)
        try:
            run.wait(60)
        except subprocess.TimeoutExpired:
            run.kill()
            run.wait()


def main() -> int:
    p = argparse.ArgumentParser(prog="teleop_hold.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--lockstep", action="store_true", help="a lockstep run (the held sample's figure is simulated)")
    args = p.parse_args()
    got = []
    for k in range(args.trials):
        hold, held, saturated = trial(args.lockstep)
        got.append((hold, held))
        print(f"trial {k}: SIGKILL -> bridge's hold {hold:.1f} ms, -> first held set point sample {held:.1f} ms, "
              f"saturated samples {saturated}", flush=True)  # fmt: skip
    a = np.array(got)
    print(f"{len(a)} trials: to the hold median {np.median(a[:, 0]):.1f} max {a[:, 0].max():.1f} ms; to the held "
          f"sample median {np.median(a[:, 1]):.1f} max {a[:, 1].max():.1f} ms")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
