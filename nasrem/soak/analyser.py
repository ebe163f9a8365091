"""The fault analyser's shared pieces: the soak's bounds, the tracking error against the plan, and the torque check
around a sensor fault (:func:`torque_check`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nasrem.config.sections import run_sections
from nasrem.initial import coordinate_system
from nasrem.soak.windows import _RingTap
from nasrem.td.planner import JointTrajectory, make_trajectory
from nasrem.wm.kinematics import CzKinematics
from nasrem.wm.robot import Robot

#: Samples kept before each fault [s] (the reference for tracking and torque).
PRE_S = 1.0


#: How long the system must stay recovered (executor RUNNING, tracking within bound) to count [s].
SETTLE_S = 0.1


#: Tracking bound floors: the error must return within max(2 x pre-fault max error, floor).
TRACKING_FLOOR_RAD = 0.005


TRACKING_FLOOR_M = 0.002


#: Span after a sensor fault whose commanded torque is compared with the torque before it [s].
TORQUE_AFTER_S = 0.05


#: Torque bound around a sensor fault: the torque may leave the trend of the cycles before the fault
#: by their noise plus this fraction of the joint's torque limit. A reading error that reached the
#: control law would move it by about K_p · A · error (PUMA, K_p = 400/s², 0.5 rad: hundreds of
#: N m, i.e. to the limit); a 10 ms NaN that SP bridges with its prediction moves it by up to ~8 %
#: (lockstep, measured) when the readings return.
TORQUE_BOUND_FRACTION = 0.10


#: Cycles after SP skipped a sample that the torque check leaves out (its velocity estimate rings).
SP_GAP_TICKS = 25


#: Cycles before a sensor fault that give the torque's trend.
TORQUE_TREND_TICKS = 100


#: A heartbeat older than this is stale for the fault report [s] (every node beats at >= 10 Hz;
#: the supervisor's own hang timeout, which triggers a restart, is longer: 1 s by default).
HEARTBEAT_STALE_S = 0.1


# -- analysis --------------------------------------------------------------------------------------
def _segments(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of every run of True in ``mask``."""
    if mask.size == 0:
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _after_sp_gap(sp_ticks: np.ndarray, ticks: np.ndarray, span: int) -> np.ndarray:
    """Mask of ``ticks`` within ``span`` ticks after SP skipped a sample (a gap in ``sp_ticks``)."""
    out = np.zeros(len(ticks), dtype=bool)
    if len(sp_ticks) < 2:
        return out
    gaps = sp_ticks[1:][np.diff(sp_ticks) > 1]
    for g in gaps:
        out |= (ticks >= g) & (ticks <= g + span)
    return out


def _r(x: float | None, digits: int = 4) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else round(float(x), digits)


def torque_check(
    ticks: np.ndarray,
    tau: np.ndarray,
    include: np.ndarray,
    start: int,
    end: int,
    torque_limits: np.ndarray,
    after_ticks: int,
    skip_joints: np.ndarray | None = None,
) -> dict[str, Any]:
    """Compare the commanded torque around a sensor fault with the torque just before it.

    The reference is the torque's trend over the :data:`TORQUE_TREND_TICKS` cycles before ``start``
    (a least-squares line per joint, extrapolated: the trajectory moves the torque steadily), and
    ``deviation`` is max over ticks ``start..end + after_ticks`` of |τ(k) - trend(k)| per joint [N m].
    The bound per joint is the largest residual of the trend before the fault (the cycle-to-cycle
    noise) plus :data:`TORQUE_BOUND_FRACTION` of the joint's torque limit. Only cycles marked in
    ``include`` count (the soak leaves out holds for a stale support record, a scheduling matter,
    and counts them in ``excluded_cycles``). Joints in ``skip_joints`` (boolean mask) are reported
    but not judged: the soak skips joints whose planned velocity reverses around the fault, where the
    friction compensation steps by twice the Coulomb friction whatever the readings.
    """
    pre = (ticks >= start - TORQUE_TREND_TICKS) & (ticks <= start - 1) & include
    win = (ticks >= start) & (ticks <= end + after_ticks)
    excluded = int((win & ~include).sum())
    win &= include
    if pre.sum() < TORQUE_TREND_TICKS // 5 or not win.any():
        return {"checked": False, "note": "too few RUNNING servo cycles around the fault", "excluded_cycles": excluded}
    x = (ticks[pre] - start).astype(float)
    A = np.vstack([np.ones_like(x), x]).T
    coef, *_ = np.linalg.lstsq(A, tau[pre], rcond=None)
    noise = np.abs(tau[pre] - A @ coef).max(axis=0)
    xw = (ticks[win] - start).astype(float)
    trend = coef[0] + np.outer(xw, coef[1])
    dev = np.abs(tau[win] - trend).max(axis=0)
    bound = noise + TORQUE_BOUND_FRACTION * torque_limits
    judged = np.ones(len(dev), dtype=bool) if skip_joints is None else ~np.asarray(skip_joints, dtype=bool)
    if not judged.any():
        return {"checked": False, "note": "every joint reverses around the fault", "excluded_cycles": excluded}
    rel = np.where(judged, dev / torque_limits, 0.0)
    return {
        "checked": True,
        "window_ticks": [int(start), int(end + after_ticks)],
        "max_deviation_nm": [round(float(v), 3) for v in dev],
        "bound_nm": [round(float(v), 3) for v in bound],
        "max_deviation_of_limit": round(float(rel.max()), 4),
        "within_bound": bool((dev[judged] <= bound[judged]).all()),
        "worst_joint": int(np.argmax(rel)) + 1,
        "skipped_joints": [int(j) + 1 for j in np.flatnonzero(~judged)],
        "excluded_cycles": excluded,
        "bound_rule": (
            f"|tau - trend of the {TORQUE_TREND_TICKS} cycles before| <= their noise + "
            f"{TORQUE_BOUND_FRACTION:.0%} of the torque limit"
        ),
    }


class FaultAnalyser:
    """Turns the samples kept around each fault into its verdict (see :func:`analyse_fault`)."""

    def __init__(self, cfg: dict[str, Any], robot: Robot, taps: list[_RingTap]) -> None:
        self.cfg = cfg
        self.robot = robot
        self.rate_hz = float(cfg["servo"]["rate_hz"])
        self.dtypes = {t.key: t.dtype for t in taps}
        self.last_tick = {t.key: t.last_tick for t in taps}
        td = run_sections(cfg).td
        self.trajectory = make_trajectory(td.trajectory)
        self.joint_space = isinstance(self.trajectory, JointTrajectory)
        self.kin = CzKinematics(robot, coordinate_system(robot, td.C_z))
        stale = cfg["wm"]["stale_after_periods"]
        dt = 1.0 / self.rate_hz
        self.stale_ticks = {
            "kinematics": max(1, math.ceil(stale)),
            "dynamics": math.ceil(stale * max(1, round(cfg["wm"]["dynamics"]["period_s"] / dt))),
        }

    def tracking_error(self, hw: np.ndarray, servo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-sample tracking error against the set point the executor commanded for that sample
        (the planner's, paused while it holds, or the operator's), joined by tick with the plant's
        true state: max |θ_d - θ| [rad] (joint space) or |x_d - x| [m] (Cartesian, tool position in
        C_z). Returns (ticks, error, index into ``hw``) of the ticks both rings hold."""
        ticks, i_hw, i_sv = np.intersect1d(hw["tick"], servo["src_tick"], return_indices=True)
        q_true = hw["q_true"][i_hw]
        err = np.empty(len(ticks))
        if self.joint_space:
            err[:] = np.abs(servo["q_d"][i_sv] - q_true).max(axis=1) if len(ticks) else 0.0
        else:
            x_d = servo["x_d"][i_sv]
            for i in range(len(ticks)):
                self.kin.update_pose(q_true[i])
                err[i] = float(np.linalg.norm(x_d[i] - self.kin.T[:3, 3]))
        return ticks, err, i_hw

    def reversing_joints(self, servo: np.ndarray, lo_tick: int, hi_tick: int) -> np.ndarray | None:
        """Joints whose commanded velocity changes sign (or rests) between two ticks (None: Cartesian)."""
        if not self.joint_space:
            return None
        m = (servo["src_tick"] >= lo_tick) & (servo["src_tick"] <= hi_tick)
        if not m.any():
            return None
        v = servo["qd_d"][m]
        return ((v.max(axis=0) > 0) & (v.min(axis=0) < 0)) | (np.abs(v).min(axis=0) == 0)


def command_age_cycles(hw: np.ndarray) -> np.ndarray:
    """Age of the command the arm applied at each of its samples (``hist.hw``: ``tick``, ``cmd_tick``,
    in tick order), in the arm's cycles: the samples from the one the command was computed from to
    this one (1 in steady state). It is the plant's servo periods, so it equals the tick difference
    unless the arm itself was late (its tick then jumps while its plant advances one period; the
    arm's command watchdog counts the same way, :mod:`nasrem.hw.arm_node`). 0 while the arm brakes
    (its own command: ``cmd_tick`` = ``tick``); the tick difference where the source sample is not
    in ``hw``."""
    ticks, src = hw["tick"], hw["cmd_tick"]
    at = np.minimum(np.searchsorted(ticks, src), max(len(ticks) - 1, 0))
    found = ticks[at] == src if len(ticks) else np.zeros(0, dtype=bool)
    return np.where(found, np.arange(len(ticks)) - at, ticks - src)
