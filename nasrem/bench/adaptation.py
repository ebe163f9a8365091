"""Adaptive control on the Panda (§2.4.3): a 2 kg payload the model does not know, tracked three ways side
by side in one bench run.

The plan is the Panda's joint sweep (``td.trajectory.generate: sweep`` on ``configs/panda_redundant.yaml``)
under computed torque, whose A, b and g are the dynamics support's:

- ``known``: the robot description carries the payload (the model and the plant alike),
- ``adaptive``: the plant carries it, the model learns it (``wm.payload.estimate`` and ``adapt``),
- ``none``: the plant carries it and the model never does (the estimate runs but is not used).

The joint tracking error is the plant's true θ against the executor's θ_d (``hist.hw`` joined with
``hist.servo`` by tick), max over the joints per sample. Its RMS is taken after the first
``LEARNING_S`` (the estimate's time to converge from nothing: the adaptive run starts as the ``none``
one) and over the whole run; the goals compare the first. The runs step the real nodes in one process
(:class:`nasrem.inprocess.InProcessNodeSet`), in lockstep: the figures are the host's, not its speed's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

CONFIG = "configs/panda_redundant.yaml"
#: The joint plan and law of the measurement (on the shipped Panda config).
JOINT_SWEEP = [
    "clock=lockstep",
    "td.servo_algorithm=computed_torque",
    "td.C_z.kind=joint",
    "td.trajectory.space=joint",
    "td.trajectory.generate=sweep",
    "td.trajectory.waypoints=null",
]
PAYLOAD = ["plant.payload_mass_kg=2", "plant.payload_com_m=[0, 0, 0.05]"]
#: The same payload in the description: the Panda's tool frame with the payload's mass, centre of mass
#: and the plant's point-mass inertia (MuJoCo gives a payload 1e-6 m kg m² on each axis).
KNOWN = (
    "robot={description: panda, tool: {xyz: [0, 0, 0.103], rpy: [0, 0, -0.7853981633974483], mass: 2.0, "
    "com: [0, 0, 0.05], inertia: [2e-6, 2e-6, 2e-6, 0, 0, 0]}}"
)
RUNS = {
    "known": [KNOWN],
    "adaptive": [*PAYLOAD, "wm.payload.estimate=true", "wm.payload.adapt=true"],
    "none": [*PAYLOAD, "wm.payload.estimate=true"],
}
LEARNING_S = 1.0


def joint_errors(overrides: list[str]) -> tuple[np.ndarray, float, float]:
    """One run: its per-sample joint error [rad] (in tick order), the servo rate [Hz] and the last payload
    mass the dynamics terms carried [kg]."""
    from nasrem.config import load_config
    from nasrem.inprocess import InProcessNodeSet
    from nasrem.run.runner import run_duration_s

    cfg = load_config(CONFIG, [*JOINT_SWEEP, *overrides])
    rate = float(cfg["servo"]["rate_hz"])
    ticks = round(run_duration_s(cfg, None) * rate)
    servo_rows, hw_rows = [], []
    with InProcessNodeSet(cfg, "lockstep") as ns:
        servo, hw = (ns.gds.ring_reader(r, start="oldest") for r in ("hist.servo", "hist.hw"))
        servo_buf, hw_buf = servo.new_buffer(4096), hw.new_buffer(4096)
        for k in range(ticks):
            ns.step(k)
            if k % 2000 == 1999 or k == ticks - 1:
                n, lost = servo.read_new(servo_buf)
                m, lost_hw = hw.read_new(hw_buf)
                assert lost == 0 and lost_hw == 0, "the rings are read every 2 s: none may overrun"
                servo_rows.append(servo_buf[:n].copy())
                hw_rows.append(hw_buf[:m].copy())
        dyn = ns.gds.reader("wm.dynamics")
        value = dyn.new_value()
        dyn.read(value)
        in_model = float(value["payload_in_model_kg"])
    s, h = np.concatenate(servo_rows), np.concatenate(hw_rows)
    index = {int(t): i for i, t in enumerate(h["tick"])}
    rows = [(index[int(t)], j) for j, t in enumerate(s["src_tick"]) if int(t) in index]
    true = h["q_true"][[i for i, _ in rows]]
    planned = s["q_d"][[j for _, j in rows]]
    return np.abs(true - planned).max(axis=1), rate, in_model


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def bench_adaptation() -> dict[str, Any]:
    """The three runs of the module docstring, their RMS errors and the ratios the goals judge."""
    out: dict[str, Any] = {"config": CONFIG, "plan": JOINT_SWEEP[1:], "learning_s": LEARNING_S}
    for name, overrides in RUNS.items():
        e, rate, in_model = joint_errors(overrides)
        out[f"rms_{name}_rad"] = round(_rms(e[round(LEARNING_S * rate) :]), 7)
        out[f"rms_{name}_whole_run_rad"] = round(_rms(e), 7)
        if name == "adaptive":
            out["adaptive_payload_in_model_kg"] = round(in_model, 4)
    out["adaptive_vs_known"] = round(out["rms_adaptive_rad"] / out["rms_known_rad"], 3)
    out["none_vs_adaptive"] = round(out["rms_none_rad"] / out["rms_adaptive_rad"], 2)
    return out


def format_adaptation(a: dict[str, Any]) -> list[str]:
    """The adaptation section's lines of the bench report."""
    lines = [f"adaptive control ({a['config']}, {', '.join(a['plan'])}), 2 kg payload:"]
    for name in RUNS:
        lines.append(
            f"  {name:<9} joint RMS {1e3 * a[f'rms_{name}_rad']:.3f} mrad after {a['learning_s']:g} s "
            f"({1e3 * a[f'rms_{name}_whole_run_rad']:.3f} mrad over the run)"
        )
    lines.append(f"  the adaptive run's model carried {a['adaptive_payload_in_model_kg']:g} kg at its end")
    lines.append(f"  adaptive / known {a['adaptive_vs_known']:.3f}, none / adaptive {a['none_vs_adaptive']:.1f}")
    return lines
