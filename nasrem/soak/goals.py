"""What each injected fault should make the system do, and how fast: the soak's per-fault goals.

A soak's fault verdicts (:func:`nasrem.soak.analyse_fault`) say what happened; this module judges them
against what should have happened. The judgement depends on the host's speed (a loaded machine
delays the detection of a dead process, widens the windows around a corrupted reading), so these are
*goals* the soak reports (``nasrem soak`` prints each as met or missed, ``make soak`` runs the CI
schedule), not assertions of the test suite, which checks the same behaviour in lockstep.

Each goal is ``{"ok": bool, "value": what was measured, "goal": the bound, "safety": False}``, named
``<fault>: <what>``. The bounds, per fault kind:

* ``kill`` of a support process: the supervisor restarts it (a new pid); a law that uses its terms
  (:func:`uses_terms_of`: a joint-space law runs on without the kinematics) holds within the
  executor's stale limit plus one period of phase (:func:`stale_limit_s`, judged from the ring), never
  runs a cycle on stale data, and resumes between the moment the data is fresh again and 0.3 s later
  (a restarted process may be late for its first cycles); the resume does not rush the arm back to
  the plan (every joint's peak speed within 1.5 x its commanded peak, at least 0.2 rad/s).
* ``stop`` shorter than the hang timeout: the heartbeat is seen stale (> 0.1 s) within 0.4 s, no
  restart; longer: the supervisor kills and restarts it between the hang timeout less 0.1 s and
  0.5 s after it.
* ``kill`` of the executor: the arm applies no command older than its watchdog
  (``plant.command_timeout_cycles``).
* ``sensor-nan`` / ``sensor-spike``: every corrupted reading SP saw is rejected, no other joint is
  marked invalid, no SP fault and no hold (a short fault is bridged), SP's output stays within 10 mrad
  of the truth, and the torque around it stays within its bound where judged.
* ``sensor-dropout`` of the wrist: the wrist is marked stale within 20 ms (plus twice the wrist's
  reading period less one sample where World Modeling asks for every k-th reading) and valid again within the
  dropout plus 50 ms; the joints stay valid, no SP fault, no hold, and the joint tracking error during
  it is within 3 x that of the second before (at least 10 mrad).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from nasrem.interfaces.vocabulary import uses_kinematics

#: The heartbeat age the soak calls stale [s] (:data:`nasrem.soak.HEARTBEAT_STALE_S`).
STALE_HEARTBEAT_SEEN_WITHIN_S = 0.4
#: How long after fresh data a restarted support's consumer may take to resume [s].
RESUME_WITHIN_S = 0.3
#: How much faster than the plan a resume may move a joint (ratio, and the floor [rad/s]).
RESUME_SPEED_RATIO = 1.5
RESUME_SPEED_FLOOR_RAD_S = 0.2
#: A hang is noticed within [timeout - early, timeout + late] [s].
HANG_NOTICED_EARLY_S = 0.1
HANG_NOTICED_LATE_S = 0.5
SP_OUTPUT_ERROR_RAD = 0.01
WRIST_STALE_WITHIN_S = 0.02
WRIST_BACK_AFTER_END_S = 0.05
DROPOUT_TRACKING_RATIO = 3.0
DROPOUT_TRACKING_FLOOR_RAD = 0.01


def stale_limit_s(cfg: dict[str, Any], target: str) -> float | None:
    """How long after a support's data stops the executor must hold [s]: its stale limit (three
    periods) plus one period of phase; None for a node whose data the executor does not age."""
    if target == "dynamics":
        period = float(cfg["wm"]["dynamics"]["period_s"])
    elif target == "kinematics":
        period = 1.0 / float(cfg["servo"]["rate_hz"])
    else:
        return None
    return 4 * period + 0.012


def uses_terms_of(cfg: dict[str, Any], target: str) -> bool:
    """Whether the executor's command uses the terms of support ``target``: the kinematics only for a
    Cartesian law or plan (:func:`nasrem.interfaces.vocabulary.uses_kinematics`), the dynamics always."""
    if target == "kinematics":
        td = cfg["td"]
        return uses_kinematics(td["servo_algorithm"], td["trajectory"]["space"] != "joint")
    return target == "dynamics"


def _goal(ok: bool, value: Any, goal: str) -> dict[str, Any]:
    return {"ok": bool(ok), "value": value, "goal": goal, "safety": False}


def fault_goals(
    faults: list[dict[str, Any]], cfg: dict[str, Any], hang_timeout_s: Callable[[str], float]
) -> dict[str, dict[str, Any]]:
    """The goals of every fault verdict in ``faults`` (a soak summary's ``faults``).

    Args:
        faults: the soak's fault verdicts.
        cfg: the run configuration (periods, the arm's watchdog).
        hang_timeout_s: the supervisor's hang timeout of a node [s], by node name.
    """
    out: dict[str, dict[str, Any]] = {}
    for f in faults:
        if f.get("injected_at_s") is None:
            continue  # not injected: the fault's own note says why
        for what, goal in _goals_of(f, cfg, hang_timeout_s).items():
            out[f"{f['fault']}: {what}"] = goal
    return out


def _goals_of(
    f: dict[str, Any], cfg: dict[str, Any], hang_timeout_s: Callable[[str], float]
) -> dict[str, dict[str, Any]]:
    kind, target = f["kind"], f["target"]
    if kind == "kill" and target == "executor":
        limit = int(cfg["plant"]["command_timeout_cycles"])
        age = f.get("tracking", {}).get("max_command_age_ticks")
        return {"arm brakes on the watchdog": _goal(age is not None and age <= limit, age, f"<= {limit} cycles")}
    if kind in ("kill", "stop"):
        return _process_goals(f, cfg, hang_timeout_s(target))
    if kind in ("sensor-nan", "sensor-spike"):
        return _reading_goals(f)
    if kind == "sensor-dropout":
        return _dropout_goals(f, cfg)
    return {}


def _process_goals(f: dict[str, Any], cfg: dict[str, Any], hang_timeout: float) -> dict[str, dict[str, Any]]:
    sup, ex = f.get("supervisor", {}), f.get("executor", {})
    goals: dict[str, dict[str, Any]] = {}
    hangs = f["kind"] == "stop" and float(f.get("duration_s") or 0.0) > hang_timeout
    if f["kind"] == "kill" or hangs:
        restarted = bool(sup.get("restarted")) and sup.get("pid_after") != sup.get("pid_before")
        goals["restarted"] = _goal(restarted, sup.get("pid_after"), "a new process")
    if hangs:
        lo, hi = hang_timeout - HANG_NOTICED_EARLY_S, hang_timeout + HANG_NOTICED_LATE_S
        t = sup.get("noticed_after_s")
        goals["hang noticed"] = _goal(t is not None and lo <= t <= hi, t, f"in [{lo:g}, {hi:g}] s")
    elif f["kind"] == "stop":
        t = sup.get("heartbeat_stale_after_s")
        goals["stale heartbeat seen"] = _goal(
            t is not None and t < STALE_HEARTBEAT_SEEN_WITHIN_S, t, f"< {STALE_HEARTBEAT_SEEN_WITHIN_S} s"
        )
        goals["not restarted"] = _goal(not sup.get("restarted"), sup.get("restarted"), "no restart")
    limit = stale_limit_s(cfg, f["target"])
    if limit is not None and not uses_terms_of(cfg, f["target"]):
        limit = None  # the command does not use this support's terms: running on is right, not stale
    if limit is not None and "running_on_stale_data_cycles" in sup:
        n = sup["running_on_stale_data_cycles"]
        goals["no cycle on stale data"] = _goal(n == 0, n, "0 cycles")
    if limit is not None and ex.get("held"):
        t = ex.get("first_hold_after_s")
        goals["held in time"] = _goal(t is not None and t <= limit, t, f"<= {limit:.3g} s")
        fresh, resumed = sup.get("data_fresh_again_after_s"), ex.get("resumed_after_s")
        ok = fresh is not None and resumed is not None and fresh - 0.002 <= resumed <= fresh + RESUME_WITHIN_S
        goals["resumed once fresh"] = _goal(ok, resumed, f"in [fresh, fresh + {RESUME_WITHIN_S}] s, fresh {fresh}")
        goals["resume does not rush"] = _resume_speed_goal(f.get("tracking", {}))
    return goals


def _resume_speed_goal(tr: dict[str, Any]) -> dict[str, Any]:
    peak, commanded = tr.get("peak_speed_rad_s"), tr.get("commanded_peak_speed_rad_s")
    if peak is None or commanded is None:
        return _goal(False, None, "peak speeds measured")
    limits = [RESUME_SPEED_RATIO * max(c, RESUME_SPEED_FLOOR_RAD_S) for c in commanded]
    ok = all(v <= lim for v, lim in zip(peak, limits, strict=True))
    return _goal(ok, [round(v, 3) for v in peak], f"<= {[round(v, 3) for v in limits]} rad/s")


def _reading_goals(f: dict[str, Any]) -> dict[str, dict[str, Any]]:
    sp, tq = f.get("sp", {}), f.get("torque", {})
    seen, rejected = sp.get("samples_seen", 0), sp.get("rejected_readings", 0)
    goals = {
        "every corrupted reading rejected": _goal(seen >= 1 and rejected == seen, f"{rejected}/{seen}", "all"),
        "other joints valid": _goal(
            sp.get("other_joints_invalid_samples") == 0, sp.get("other_joints_invalid_samples"), "0 samples"
        ),
        "bridged without a hold": _goal(
            sp.get("sp_fault_cycles") == 0 and not f.get("executor", {}).get("held"),
            {"sp_fault_cycles": sp.get("sp_fault_cycles"), "held": f.get("executor", {}).get("held")},
            "no SP fault, no hold",
        ),
        "SP output near the truth": _goal(
            (sp.get("max_position_error_rad") or 0.0) <= SP_OUTPUT_ERROR_RAD,
            sp.get("max_position_error_rad"),
            f"<= {SP_OUTPUT_ERROR_RAD} rad",
        ),
        "no torque over its limit": _goal(tq.get("limit_violations") == 0, tq.get("limit_violations"), "0"),
    }
    if tq.get("checked"):
        goals["torque within its bound"] = _goal(
            bool(tq.get("within_bound")), tq.get("max_deviation_of_limit"), "within the trend's noise + 10 %"
        )
    return goals


def wrist_stale_within_s(cfg: dict[str, Any]) -> float:
    """How soon a wrist dropout must be marked stale [s]: ``WRIST_STALE_WITHIN_S`` at every reading; at
    every k-th (``sp.request``'s wrist rate outside TD's force windows) up to k - 1 samples more until
    the first missing reading is due, and as many again in ``sp.wrist.dropout_after_s``'s allowance."""
    req = cfg["sp"]["request"]
    every = int(req["wrist_rate_divider"]) * int(req["rate_divider"])
    return WRIST_STALE_WITHIN_S + 2 * (every - 1) / float(cfg["servo"]["rate_hz"])


def _dropout_goals(f: dict[str, Any], cfg: dict[str, Any]) -> dict[str, dict[str, Any]]:
    sp, tr = f.get("sp", {}), f.get("tracking", {})
    stale, back = sp.get("wrist_stale_after_s"), sp.get("wrist_valid_again_after_s")
    stale_within = wrist_stale_within_s(cfg)
    back_within = float(f.get("duration_s") or 0.0) + WRIST_BACK_AFTER_END_S
    rms_bound = max(DROPOUT_TRACKING_RATIO * (tr.get("rms_before") or 0.0), DROPOUT_TRACKING_FLOOR_RAD)
    return {
        "wrist marked stale": _goal(stale is not None and stale <= stale_within, stale, f"<= {stale_within:g} s"),
        "wrist valid again": _goal(back is not None and back <= back_within, back, f"<= {back_within:g} s"),
        "joints unaffected": _goal(
            sp.get("joints_invalid_samples") == 0
            and sp.get("sp_fault_cycles") == 0
            and not f.get("executor", {}).get("held"),
            {"joints_invalid_samples": sp.get("joints_invalid_samples"), "held": f.get("executor", {}).get("held")},
            "no invalid joint, no SP fault, no hold",
        ),
        "tracking as before": _goal(
            tr.get("rms_during") is not None and tr["rms_during"] <= rms_bound,
            tr.get("rms_during"),
            f"<= {rms_bound:.3g} rad",
        ),
    }
