"""Checks of keys that only make sense together, and of the values a node would otherwise find wrong
when it starts: every one runs in :func:`~nasrem.config.validation.validate`, before any process starts
(and again for each ``nasrem set``), so no node validates its configuration."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nasrem.config.robot_facts import RobotFacts
from nasrem.errors import ConfigError
from nasrem.interfaces.vocabulary import CARTESIAN_ALGORITHMS


def check_task_space(cfg: dict[str, Any]) -> None:
    """Refuse what job assignment cannot map (the task-space contract): a joint-space law has no θ_d
    for a Cartesian plan; in teleoperation and shared control a C_o in the other space than the plan's is
    mapped through the kinematics (nasrem.td.space_mapping; a Cartesian one must then be world, and none
    under hybrid_force); a Cartesian C_o on a Cartesian plan must be of C_z's kind; world C_o and C_z may
    differ in T_w and T_ee (job assignment composes them, nasrem.td.operator_mapping), except under
    hybrid_force, whose f_0 is along C_z's axes.
    """
    try:
        _task_space_keys(cfg)
    except ConfigError as exc:
        # the combination is at fault: a --set of any of its keys is the source
        exc.also_keys = ("operator.algorithm", "operator.C_o", "td.C_z", "td.servo_algorithm", "td.trajectory.space")
        raise


def _task_space_keys(cfg: dict[str, Any]) -> None:
    td, op = cfg["td"], cfg["operator"]
    space = td["trajectory"]["space"]
    if space == "cartesian" and td["servo_algorithm"] not in CARTESIAN_ALGORITHMS:
        raise ConfigError(
            "td.servo_algorithm",
            f"{td['servo_algorithm']} is a joint-space law: it has no joint set point for a Cartesian plan "
            f"(td.trajectory.space: cartesian); use {' or '.join(sorted(CARTESIAN_ALGORITHMS))}, or a joint plan",
        )
    if op["algorithm"] == "autonomous":
        return
    co, cz = op["C_o"], td["C_z"]
    who = f"operator.algorithm {op['algorithm']}"
    if (co["kind"] == "joint") != (space == "joint"):
        # mapped through the kinematics at the set point (nasrem.td.space_mapping)
        if td["servo_algorithm"] == "hybrid_force":
            raise ConfigError(
                "operator.C_o.kind",
                f"with {who} under hybrid_force the operator's f_0 is along td.C_z's axes: C_o must be Cartesian "
                f"like the plan, not {co['kind']}",
            )
        if space == "joint" and co["kind"] != "world":
            raise ConfigError(
                "operator.C_o.kind",
                f"with {who} on a joint plan a Cartesian C_o is followed by inverse kinematics from a world "
                f"system: C_o {co['kind']} cannot be mapped (use world)",
            )
        return
    if space != "cartesian":
        return
    frames_differ = co["T_w"] != cz["T_w"] or co["T_ee"] != cz["T_ee"]
    if co["kind"] != cz["kind"] or (frames_differ and co["kind"] != "world"):
        raise ConfigError(
            "operator.C_o",
            f"with {who} the operator's Cartesian set point is mapped into C_z by composing the frames of two "
            f"world systems only: C_o (kind {co['kind']}, T_w, T_ee) must be of td.C_z's kind ({cz['kind']}), "
            "and equal to it unless both are world",
        )
    if frames_differ and td["servo_algorithm"] == "hybrid_force":
        raise ConfigError(
            "operator.C_o",
            f"with {who} under hybrid_force the operator's f_0 is along td.C_z's axes: C_o's T_w and T_ee must "
            "equal td.C_z's",
        )


def check_node_sections(cfg: dict[str, Any], facts: RobotFacts) -> None:
    """What the nodes take as given: the scripted master's vectors fit C_o, the scripted obstacle motion
    names configured obstacles (normalised in place to {index, amplitude, period_s, start_s}), the
    block-triangular inverse has a spherical wrist to work on, and the payload estimate's filter is below
    the dynamics period's Nyquist rate."""
    op = cfg["operator"]
    n = cfg["dof"] if op["C_o"]["kind"] == "joint" else 6
    for name in ("amplitude", "frequency_hz"):
        size = len(op["script"][name])
        if size not in (1, n):
            raise ConfigError(
                f"operator.script.{name}", f"expected 1 or {n} values for C_o = {op['C_o']['kind']}, got {size}"
            )
    cfg["prim"]["obstacle_motion"] = _obstacle_motion(cfg["prim"]["obstacle_motion"], len(cfg["obstacles"]))
    if cfg["wm"]["kinematics"]["inverse"] == "block_triangular" and facts.spherical_wrist is False:
        exc = ConfigError(
            "wm.kinematics.inverse",
            f"block_triangular needs a 6-joint arm whose last three axes meet (a spherical wrist); "
            f"{facts.name or 'this robot'} has none: use singularity_robust",
        )
        exc.also_keys = ("robot",)
        raise exc
    payload, period_s = cfg["wm"]["payload"], cfg["wm"]["dynamics"]["period_s"]
    if payload["adapt"] and not payload["estimate"]:
        raise ConfigError("wm.payload.adapt", "adapts to the payload estimate: needs wm.payload.estimate true")
    nyquist_hz = 0.5 / period_s
    if payload["estimate"] and payload["filter_hz"] >= nyquist_hz:
        raise ConfigError(
            "wm.payload.filter_hz",
            f"{payload['filter_hz']} Hz must be below {nyquist_hz:g} Hz: the estimator takes one filtered "
            "sample per dynamics period (wm.dynamics.period_s)",
        )


def _obstacle_motion(spec: Any, n_obstacles: int) -> list[dict[str, Any]]:
    """``prim.obstacle_motion``: [{index, amplitude: [x, y, z] m, period_s (4), start_s (0)}], indices of obstacles."""
    if not isinstance(spec, list):
        raise ConfigError("prim.obstacle_motion", "expected a list of {index, amplitude, period_s, start_s}")
    out = []
    for i, m in enumerate(spec):
        key = f"prim.obstacle_motion[{i}]"
        if not isinstance(m, dict) or "index" not in m or "amplitude" not in m:
            raise ConfigError(key, "expected {index, amplitude: [x, y, z] m, period_s, start_s}")
        for k in m:
            if k not in ("index", "amplitude", "period_s", "start_s"):
                raise ConfigError(f"{key}.{k}", "unknown key; allowed: index, amplitude, period_s, start_s")
        idx = m["index"]
        if not isinstance(idx, int) or isinstance(idx, bool) or not 0 <= idx < n_obstacles:
            raise ConfigError(f"{key}.index", f"{idx!r} is not an obstacle index (0..{n_obstacles - 1})")
        amp = m["amplitude"]
        if not isinstance(amp, list) or len(amp) != 3 or not all(_is_number(a) for a in amp):
            raise ConfigError(f"{key}.amplitude", "expected 3 values [m]")
        period, start = m.get("period_s", 4.0), m.get("start_s", 0.0)
        if not _is_number(period) or not period > 0:
            raise ConfigError(f"{key}.period_s", f"expected a period > 0 [s], got {period!r}")
        if not _is_number(start) or start < 0:
            raise ConfigError(f"{key}.start_s", f"expected a time >= 0 [s], got {start!r}")
        out.append(
            {"index": idx, "amplitude": [float(a) for a in amp], "period_s": float(period), "start_s": float(start)}
        )
    return out


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def plan_in_the_start_tool_frame(cfg: dict[str, Any]) -> None:
    """A Cartesian plan in C_z = end_effector (§4.1.2: motions along the tool's own axes): its waypoints are
    poses relative to the tool frame where the arm starts (``plant.initial_q``). That is the world system
    whose reference frame is that tool frame: ``td.C_z`` becomes ``{kind: world, T_w: the base in it,
    T_ee}`` (the given one kept as ``C_z_given``), and every process plans, controls and reports in it.
    The tool frame at the start is the description's own forward kinematics (the frames every model shares)."""
    from nasrem.description.robot_description import RobotDescription, pose_from_xyz_rpy, xyz_rpy_from_pose

    td, given_q = cfg["td"], cfg["plant"]["initial_q"]
    if given_q is None:
        raise ConfigError(
            "plant.initial_q",
            "missing: a Cartesian plan in C_z = end_effector is relative to the tool frame at the start "
            "(td.C_z.kind), so the start configuration must be given",
        )
    desc = RobotDescription.load(cfg["robot"])
    cz = td["C_z"]
    T_ee = cz["T_ee"]
    tool = pose_from_xyz_rpy(np.array(T_ee["xyz"]), np.array(T_ee["rpy"])) if T_ee is not None else None
    T_start = desc.tool_pose(np.asarray(given_q, dtype=float), tool)
    xyz, rpy = xyz_rpy_from_pose(np.linalg.inv(T_start) @ desc.T_world_base)
    cfg["C_z_given"] = dict(cz)
    td["C_z"] = {"kind": "world", "T_w": {"xyz": xyz, "rpy": rpy}, "T_ee": T_ee}
