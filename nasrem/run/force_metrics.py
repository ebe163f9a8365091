"""The run summary's ``force`` section: how well a ``hybrid_force`` run's force task pressed and slid.

Measured against MuJoCo's own contact force at the tool tip (``hist.hw.contact_force``, from
``mj_contactForce``: not the wrist sensor's reading), along the force direction n, with the same
figures against the sensor (``hist.servo.wrench``, the world model's wrench in C_z) beside them:

- ``settle_s``: from the first contact until the force stays within 5 % of the set point, up to the
  release;
- ``rms_error_n``: RMS of (force - set point) from settling to the release (the slide included);
- ``overshoot_ratio``: the peak force from the first contact to the release over the set point;
- ``motion_rms_error_m``: RMS of the position error along the slide while sliding;
- ``surface``: the mean penetration [m] and the surface's stiffness [N/m] (force over penetration)
  over the settled part, as measured;
- ``steady_rms_error_n``: RMS of (force - the force set point of the tick) over the pressing samples whose
  set point has stood for ``STEADY_S``. In teleoperation (``set_by: operator``) and shared control
  (``shared``: the task's set point blended with the operator's) the only force figure: the three
  above, which compare with ``td.force.set_point_n``, are null there.

:class:`ForceRecorder` collects the samples of the force task's phases from the history rings (joined by
tick); :func:`force_metrics` computes the figures from them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nasrem.config.sections import ForceConfig, section_of
from nasrem.interfaces.vocabulary import ForcePhase
from nasrem.td.force_task import ForceTaskParams

#: The band around the set point the force settles into (a share of the set point).
SETTLE_BAND = 0.05
#: A set point that has stood this long [s] is steady (``steady_rms_error_n``).
STEADY_S = 0.3
_CAP = 1 << 17  # samples of the force task kept (131 s at 1 kHz; a longer task keeps its first 131 s)


class ForceRecorder:
    """The samples of the force task (phases approach to release), by tick, for :func:`force_metrics`.

    Args:
        cfg: the run's configuration (``td.force``, ``td.C_z`` for the world-to-C_z rotation).
        R_ref_world: the rotation of C_z's reference frame in the world (3x3): the true contact force
            is in world axes, the task's direction in C_z's.
    """

    def __init__(self, cfg: dict[str, Any], R_ref_world: np.ndarray) -> None:
        self.params = ForceTaskParams.from_config(section_of(ForceConfig, cfg["td"]["force"]))
        self.rate_hz = float(cfg["servo"]["rate_hz"])
        self.n = self.params.direction
        slide = self.params.slide_m
        self.slide_dir = slide / np.linalg.norm(slide) if slide.any() else np.zeros(3)
        self.R_ref_world = np.asarray(R_ref_world, dtype=float)
        self.tick0: int | None = None
        self.phase = np.zeros(_CAP, dtype=np.uint8)
        self.f_true = np.full(_CAP, np.nan)
        self.depth = np.full(_CAP, np.nan)
        self.f_sensor = np.full(_CAP, np.nan)
        self.slide_error = np.full(_CAP, np.nan)
        self.f_set = np.full(_CAP, np.nan)
        self.set_by = {"autonomous": "task", "teleoperation": "operator"}.get(cfg["operator"]["algorithm"], "shared")
        self.final_phase = int(ForcePhase.NONE)

    def _slots(self, ticks: np.ndarray) -> np.ndarray:
        assert self.tick0 is not None
        k = ticks - self.tick0
        return np.where((k >= 0) & (k < _CAP), k, -1)

    def on_servo(self, s: np.ndarray) -> None:
        """A chunk of ``hist.servo`` samples."""
        phases = s["force_phase"]
        self.final_phase = int(phases[-1])
        active = (phases >= ForcePhase.APPROACH) & (phases <= ForcePhase.RELEASE)
        if not active.any():
            return
        if self.tick0 is None:
            self.tick0 = int(s["src_tick"][np.argmax(active)])
        k = self._slots(s["src_tick"][active])
        ok = k >= 0
        k = k[ok]
        self.phase[k] = phases[active][ok]
        self.f_sensor[k] = s["wrench"][active][ok][:, :3] @ self.n
        self.f_set[k] = s["f_d"][active][ok][:, :3] @ self.n
        err = s["x_d"][active][ok] - s["x"][active][ok]
        self.slide_error[k] = err @ self.slide_dir

    def on_hw(self, h: np.ndarray) -> None:
        """A chunk of ``hist.hw`` samples (kept for the ticks of the force task's samples)."""
        if self.tick0 is None:
            return
        k = self._slots(h["tick"])
        ok = k >= 0
        f_cz = h["contact_force"][ok] @ self.R_ref_world.T  # world → C_z axes
        self.f_true[k[ok]] = f_cz @ self.n
        self.depth[k[ok]] = h["contact_depth_m"][ok]

    def summary(self) -> dict[str, Any]:
        """The ``force`` section (module docstring)."""
        return force_metrics(
            self.phase, self.f_true, self.f_sensor, self.slide_error, self.depth, self.params, self.rate_hz,
            self.final_phase, f_set=self.f_set, set_by=self.set_by,
        )  # fmt: skip


def _r(x: float | None, digits: int = 5) -> float | None:
    return None if x is None or not math.isfinite(x) else float(f"{x:.{digits}g}")


def _against(force: np.ndarray, contact: int, release: int, f_set: float, rate_hz: float) -> dict[str, Any]:
    """settle_s, rms_error_n, overshoot_ratio of one force signal on [contact, release)."""
    seg = force[contact:release]
    if seg.size == 0 or np.isnan(seg).all():
        return {"settle_s": None, "rms_error_n": None, "overshoot_ratio": None}
    err = seg - f_set  # (NaN where a tick has no sample: a real-time arm that was late skips tick numbers)
    outside = np.flatnonzero(np.abs(np.nan_to_num(err, nan=0.0)) > SETTLE_BAND * f_set)
    settle = int(outside[-1]) + 1 if outside.size else 0
    settled = err[settle:]
    settled = settled[np.isfinite(settled)]
    return {
        "settle_s": _r(settle / rate_hz) if settle < seg.size else None,
        "rms_error_n": _r(float(np.sqrt(np.mean(settled**2)))) if settled.size else None,
        "overshoot_ratio": _r(float(np.nanmax(seg)) / f_set),
        "settled_from_tick_offset": settle,
    }


def force_metrics(
    phase: np.ndarray,
    f_true: np.ndarray,
    f_sensor: np.ndarray,
    slide_error: np.ndarray,
    depth: np.ndarray,
    params: ForceTaskParams,
    rate_hz: float,
    final_phase: int,
    *,
    f_set: np.ndarray | None = None,
    set_by: str = "task",
) -> dict[str, Any]:
    """The figures of the module docstring from per-tick arrays that start at the task's first sample
    (``f_set``: the force set point along n of each tick [N])."""
    f_goal = params.set_point_n
    out: dict[str, Any] = {
        "set_point_n": f_goal,
        "completed": final_phase == ForcePhase.DONE,
        "final_phase": ForcePhase(final_phase).name.lower(),
        "reference": "MuJoCo contact force at the tool tip (mj_contactForce), along the force direction",
        "set_by": set_by,
        "steady_rms_error_n": None if f_set is None else _steady_rms(phase, f_true, f_set, rate_hz),
    }
    touching = np.flatnonzero(np.nan_to_num(f_true) > 0.0)
    if touching.size == 0:
        out.update(contact=False, settle_s=None, rms_error_n=None, overshoot_ratio=None, motion_rms_error_m=None)
        return out
    contact = int(touching[0])
    released = np.flatnonzero(phase == ForcePhase.RELEASE)
    pressed = np.flatnonzero((phase == ForcePhase.PRESS) | (phase == ForcePhase.SLIDE))
    release = int(released[0]) if released.size else (int(pressed[-1]) + 1 if pressed.size else contact)
    true = _against(f_true, contact, release, f_goal, rate_hz)
    settle_at = contact + true.pop("settled_from_tick_offset", 0)
    sensor = _against(f_sensor, contact, release, f_goal, rate_hz)
    sensor.pop("settled_from_tick_offset", None)
    sliding = np.flatnonzero(phase == ForcePhase.SLIDE)
    motion = slide_error[sliding]
    motion = motion[np.isfinite(motion)]
    settled = slice(settle_at, release)
    d = depth[settled]
    f = f_true[settled]
    mean_depth = float(np.nanmean(d)) if d.size and np.isfinite(d).any() else math.nan
    out.update(
        contact=True,
        contact_s=_r(contact / rate_hz),
        press_to_release_s=_r((release - contact) / rate_hz),
        **true,
        motion_rms_error_m=_r(float(np.sqrt(np.mean(motion**2)))) if motion.size else None,
        sensor=sensor,
        surface={
            "mean_penetration_m": _r(mean_depth),
            "stiffness_n_m": _r(float(np.nanmean(f)) / mean_depth) if mean_depth > 0 else None,
        },
    )
    if set_by != "task":  # the set point is not td.force.set_point_n
        out.update(settle_s=None, rms_error_n=None, overshoot_ratio=None)
        out["sensor"] = dict.fromkeys(out.get("sensor", {}))
    return out


def _steady_rms(phase: np.ndarray, f_true: np.ndarray, f_set: np.ndarray, rate_hz: float) -> float | None:
    """RMS of f_true - f_set over the pressing ticks whose set point has stood for ``STEADY_S``."""
    i = np.arange(f_set.size)
    changed = np.ones(f_set.size, dtype=bool)
    changed[1:] = ~(np.abs(np.diff(f_set)) <= 1e-9)  # (NaN, a tick without a sample, counts as a change)
    since = i - np.maximum.accumulate(np.where(changed, i, 0))
    pressing = (phase == ForcePhase.PRESS) | (phase == ForcePhase.SLIDE)
    steady = pressing & (since >= STEADY_S * rate_hz) & np.isfinite(f_true)
    if not steady.any():
        return None
    return _r(float(np.sqrt(np.mean((f_true[steady] - f_set[steady]) ** 2))))
