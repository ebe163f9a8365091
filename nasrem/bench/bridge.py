"""The command interface and the Zenoh bridge, measured side by side in real-time runs of the idle PUMA.

- command-to-motion latency: from a client's send to the sensor sample whose command first moves the
  arm toward the goal (the first ``hist.servo`` sample whose θ_d leaves the rest it held, its time the
  arm's ``t_sample_ns`` in ``hist.hw``), for a local client (:class:`nasrem.client.Arm`) and for a
  client in another process over Zenoh on loopback (:mod:`nasrem.bridge.remote`); p50, p99;
- the state rate a remote subscriber sustains (``sp.joint_state`` published at up to 1 kHz);
- the bridge's CPU share, and the servo chain's sensor-to-torque p99 and executor misses with the bridge
  on against off, in alternating pairs (within noise: the on-off difference inside the off-off spread).

All clocks are the host's monotonic clock (the client processes run on the same machine).
"""

from __future__ import annotations

import copy
import json
import statistics
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np

from nasrem.errors import NasremError

#: Each command: a small joint move, then a rest before the next.
MOVE_RAD = 0.05
MOVE_S = 0.3
REST_S = 0.4
#: What a run needs besides its moves: its start-up, the client's connection [s].
STARTUP_MARGIN_S = 5.0

REMOTE_CLIENT = """
import json, sys, time, numpy as np, nasrem
from nasrem.client.local import ClientError
endpoint, n, move, dur, rest, rate_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), \\
    float(sys.argv[5]), float(sys.argv[6])
for _ in range(300):
    try:
        arm = nasrem.connect(endpoint, name="bench-remote")
        break
    except ClientError:
        time.sleep(0.1)
sends = []
q = arm.state().q
for i in range(n):
    goal = q + (move if i % 2 == 0 else 0.0)
    t0 = time.monotonic_ns()
    cmd = arm.move_joints(goal, duration=dur)
    sends.append([t0, cmd.id])
    cmd.wait(30)
    time.sleep(rest)
got = []
if rate_s > 0:
    it = arm.subscribe("sp.joint_state", rate_hz=100000)
    t_end = time.monotonic() + rate_s
    for rec in it:
        got.append(int(rec["src_tick"]))
        if time.monotonic() >= t_end:
            break
arm.close()
print(json.dumps({"sends": sends, "received": len(got), "distinct": len(set(got)), "seconds": rate_s}))
"""


def _onsets(servo: np.ndarray, hw: np.ndarray) -> list[int]:
    """Times [ns] of the samples at which θ_d leaves a rest (constant for at least 50 samples)."""
    t_of = dict(zip(hw["tick"].tolist(), hw["t_sample_ns"].tolist(), strict=True))
    q_d = servo["q_d"]
    moved = np.any(q_d[1:] != q_d[:-1], axis=1)
    out, still = [], 0
    for i, m in enumerate(moved):
        if not m:
            still += 1
            continue
        if still >= 50:
            tick = int(servo["src_tick"][i + 1])
            if tick in t_of:
                out.append(int(t_of[tick]))
        still = 0
    return out


def _latencies_ms(sends: list[int], onsets: list[int]) -> list[float]:
    """Each send's latency to the first motion onset after it [ms]."""
    out = []
    for t0 in sends:
        later = [t for t in onsets if t >= t0]
        if later:
            out.append((later[0] - t0) / 1e6)
    return out


def _pct(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    a = np.asarray(values)
    return {"p50": round(float(np.percentile(a, 50)), 2), "p99": round(float(np.percentile(a, 99)), 2), "n": len(a)}


def _one_run(cfg: dict[str, Any], duration_s: float, bridge: bool, commands: int, rate_s: float) -> dict[str, Any]:
    """One real-time run: local commands (bridge off) or remote ones over Zenoh (bridge on)."""
    from nasrem.client.local import Arm
    from nasrem.run import run

    c = copy.deepcopy(cfg)
    c["clock"] = "realtime"
    # Side by side on whatever the host is now: a start-up budget refusing a busy hour gives no figures.
    c["servo"] = {**c["servo"], "startup_budget": False}
    port = 7447 + 13
    c["bridge"] = {**c["bridge"], "listen": [f"tcp/127.0.0.1:{port}"], "commands": True}
    if rate_s > 0:
        c["bridge"]["records"] = {**c["bridge"]["records"], "sp.joint_state": 1000}
        c["bridge"]["rate_hz"] = 1000.0
    state: dict[str, Any] = {"sends": [], "remote": None, "started": False}

    def local_client(segment: str) -> None:
        with Arm(segment, name="bench-local") as arm:
            deadline = time.monotonic() + 30
            while arm.state().mode != "running" and time.monotonic() < deadline:
                time.sleep(0.05)
            q = arm.state().q
            for i in range(commands):
                t0 = time.monotonic_ns()
                cmd = arm.move_joints(q + (MOVE_RAD if i % 2 == 0 else 0.0), duration=MOVE_S)
                state["sends"].append(t0)
                cmd.wait(30)
                time.sleep(REST_S)

    def remote_client() -> None:
        args = [f"zenoh:tcp/127.0.0.1:{port}", str(commands), str(MOVE_RAD), str(MOVE_S), str(REST_S), str(rate_s)]
        p = subprocess.run([sys.executable, "-c", REMOTE_CLIENT, *args], capture_output=True, text=True, timeout=300)
        state["remote"] = json.loads(p.stdout) if p.returncode == 0 else {"error": p.stderr[-500:]}

    def on_poll(sup: Any, mon: Any, health: Any) -> None:
        if state["started"] or mon.servo_samples < 3000:  # past the start-up (its first commands are slower)
            return
        state["started"] = True
        target = remote_client if bridge else (lambda: local_client(sup.gds.name))
        state["thread"] = threading.Thread(target=target, daemon=True)
        state["thread"].start()

    def on_end(sup: Any, mon: Any, summary: dict[str, Any]) -> None:
        servo = sup.gds.ring_reader("hist.servo", start="oldest")
        hw = sup.gds.ring_reader("hist.hw", start="oldest")
        bs, bh = servo.new_buffer(1 << 16), hw.new_buffer(1 << 16)
        n, _ = servo.read_new(bs)
        m, _ = hw.read_new(bh)
        state["onsets"] = _onsets(bs[:n], bh[:m])

    s = run(c, duration_s, quiet=True, on_poll=on_poll, on_end=on_end, bridge=bridge)
    if "thread" in state:
        state["thread"].join(60)
    if s["exit_code"]:
        raise NasremError(f"bridge {'on' if bridge else 'off'} run failed: {s.get('stop_reason')}")
    remote = state["remote"] or {}
    if "error" in remote:
        raise NasremError(f"the remote client failed: {remote['error']}")
    sends = [t for t, _ in remote.get("sends", [])] if bridge else state["sends"]
    figures: dict[str, Any] = {
        "bridge": bridge,
        "sensor_to_torque_p99_us": (s["latency_us"]["sensor_to_torque"] or {}).get("p99"),
        "executor_miss_rate": s["nodes"]["executor"]["miss_rate"],
        "command_to_motion_ms": _latencies_ms(sends, state.get("onsets", [])),
    }
    if bridge:
        figures["bridge_cpu_share"] = s["bridge"]["cpu_share"]
        if rate_s > 0:
            figures["remote_state_rate_hz"] = round(remote["distinct"] / remote["seconds"], 1)
    return figures


def check_duration(duration_s: float, commands: int) -> None:
    """The clients' moves must end inside the run (start-up and the remote client's first slot claim
    take a few seconds more): else the run ends under a waiting client, which only says "no answer"."""
    need_s = commands * (MOVE_S + REST_S) + STARTUP_MARGIN_S
    if duration_s < need_s:
        raise NasremError(f"--duration {duration_s:g} s is too short for {commands} commands: at least {need_s:g} s")


def bench_bridge(cfg: dict[str, Any], duration_s: float, repeats: int, commands: int = 12) -> dict[str, Any]:
    """``repeats`` off/on pairs in alternating order, then one run for the remote subscriber's rate."""
    check_duration(duration_s, commands)
    runs: dict[str, list[dict[str, Any]]] = {"off": [], "on": []}
    for r in range(repeats):
        for mode in ("off", "on") if r % 2 == 0 else ("on", "off"):
            runs[mode].append(_one_run(cfg, duration_s, mode == "on", commands, 0.0))
    rate_run = _one_run(cfg, duration_s, True, 2, 5.0)

    def values(mode: str, key: str) -> list[float]:
        return [r[key] for r in runs[mode] if r[key] is not None]

    out: dict[str, Any] = {"duration_s": duration_s, "repeats": repeats, "runs": runs, "rate_run": rate_run}
    for key in ("sensor_to_torque_p99_us", "executor_miss_rate"):
        off, on = values("off", key), values("on", key)
        out[key] = {
            "off": off,
            "on": on,
            "off_spread": max(off) - min(off) if off else None,
            "on_minus_off_median": statistics.median(on) - statistics.median(off) if off and on else None,
        }
        spread, diff = out[key]["off_spread"], out[key]["on_minus_off_median"]
        out[key]["within_noise"] = spread is not None and diff is not None and abs(diff) <= spread
    out["command_to_motion_ms"] = {
        "local": _pct([x for r in runs["off"] for x in r["command_to_motion_ms"]]),
        "zenoh": _pct([x for r in runs["on"] for x in r["command_to_motion_ms"]]),
    }
    out["bridge_cpu_share"] = statistics.median([r["bridge_cpu_share"] for r in runs["on"]]) if runs["on"] else None
    out["remote_state_rate_hz"] = rate_run.get("remote_state_rate_hz")
    out["rate_run_bridge_cpu_share"] = rate_run.get("bridge_cpu_share")
    return out


def format_bridge(b: dict[str, Any]) -> list[str]:
    c2m = b["command_to_motion_ms"]
    lines = [
        f"bridge: {b['repeats']} off/on pairs of {b['duration_s']:g} s (real time, configs/puma_idle.yaml)",
        f"  command to motion [ms]: local {c2m['local']}, over Zenoh on loopback {c2m['zenoh']}",
        f"  remote subscriber: {b['remote_state_rate_hz']} samples/s of sp.joint_state (published at up to 1 kHz),"
        f" bridge CPU {b['rate_run_bridge_cpu_share']} of a core",
        f"  bridge CPU with the default records: {b['bridge_cpu_share']} of a core",
    ]
    for key in ("sensor_to_torque_p99_us", "executor_miss_rate"):
        v = b[key]
        lines.append(
            f"  {key}: off {v['off']}, on {v['on']}; on-off median {v['on_minus_off_median']}, off spread "
            f"{v['off_spread']}: {'within noise' if v['within_noise'] else 'NOT within noise'}"
        )
    return lines
