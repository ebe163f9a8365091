"""The robot's self-test before the first torque, and ``nasrem robot check ROBOT``.

The world model (Pinocchio, :class:`~nasrem.wm.robot.Robot`) and the simulated arm (MuJoCo: the
YAML robot's exported MJCF, or a URDF/MJCF robot's own file through MuJoCo's compiler) are two
readings of one description; before a run drives the arm they are held against each other and
against finite differences:

- **limits**: each joint's position limits ordered, its speed, acceleration and torque limits
  positive; the start configuration inside the position limits;
- **kinematics**: the tool's Jacobian in every C_z frame (``world``, ``end_effector``) against central
  differences of the forward kinematics, at :data:`CONFIGURATIONS` configurations inside the limits,
  to :data:`JACOBIAN_TOL` (relative to the Jacobian's largest entry);
- **the plant's kinematics**: its tool site's pose against the world model's forward kinematics, to
  :data:`KINEMATICS_TOL`;
- **dynamics** (where the description has them): the joint-space inertia A(θ) and the bias
  C(θ, θ̇) θ̇ + g(θ) against MuJoCo's (``mj_fullM``, ``qfrc_bias``) at the same configurations with random
  speeds, to :data:`DYNAMICS_TOL` relative; gravity at the start configuration holdable within the
  torque limits.

A failed check stops a run before any process starts (exit 2, one line saying what differs and by
how much); ``robot_check: false`` (or ``--skip-robot-check``) skips it.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from nasrem.config.sections import run_sections
from nasrem.description.mjcf import WRIST_SITE, load_plant
from nasrem.description.robot_description import RobotDescription
from nasrem.errors import ConfigError, KinematicsError
from nasrem.initial import coordinate_system, with_start_configuration
from nasrem.td.planner import CartesianTrajectory, make_trajectory
from nasrem.wm.kinematics import CzKinematics, solve_ik
from nasrem.wm.representations import so3_log
from nasrem.wm.robot import JACOBIAN_FRAMES, Robot

CONFIGURATIONS = 5
JACOBIAN_TOL = 1e-6
KINEMATICS_TOL = 1e-9  # [m], rotation-matrix entries
DYNAMICS_TOL = 1e-6
FD_STEP = 1e-6  # [rad | m]


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


def _configurations(desc: RobotDescription, q0: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """The start configuration and random ones inside the limits (±1 rad or ±0.1 m where unlimited)."""
    lo, hi = desc.position_limits()
    span = np.where(desc.is_prismatic(), 0.1, 1.0)
    lo_ = np.where(np.isfinite(lo), lo, q0 - span)
    hi_ = np.where(np.isfinite(hi), hi, q0 + span)
    margin = 0.02 * (hi_ - lo_)
    return [q0] + [rng.uniform(lo_ + margin, hi_ - margin) for _ in range(CONFIGURATIONS - 1)]


def _fd_jacobian(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    """Central differences of the tool pose: [v; ω] in world axes, or in the tool's for end_effector."""
    J = np.zeros((6, robot.dof))
    R = robot.forward_kinematics(q)[:3, :3]
    for i in range(robot.dof):
        dq = np.zeros(robot.dof)
        dq[i] = FD_STEP
        Tp, Tm = robot.forward_kinematics(q + dq), robot.forward_kinematics(q - dq)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * FD_STEP)
        J[3:, i] = so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * FD_STEP)
    if frame == "end_effector":
        J[:3] = R.T @ J[:3]
        J[3:] = R.T @ J[3:]
    return J


def run_checks(desc: RobotDescription, q0: np.ndarray | None = None, seed: int = 0) -> list[Check]:
    """Every check of the module docstring, in order; ``q0``: the start configuration (default: the
    middle of the limits, 0 where a joint has none)."""
    checks: list[Check] = []
    names = desc.joint_names()
    lo, hi = desc.position_limits()
    if q0 is None:
        finite = np.isfinite(lo) & np.isfinite(hi)
        q0 = np.where(finite, (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0)) / 2, 0.0)
    q0 = np.asarray(q0, dtype=float)
    bad = [n for n, a, b in zip(names, lo, hi, strict=True) if np.isfinite(a) and np.isfinite(b) and not a < b]
    for what, values in (
        ("velocity", desc.velocity_limits()),
        ("acceleration", desc.acceleration_limits()),
        ("torque", desc.torque_limits()),
    ):
        bad += [f"{n} {what} limit {v:g}" for n, v in zip(names, values, strict=True) if not v > 0]
    checks.append(Check("limits", not bad, "consistent" if not bad else "not positive or ordered: " + ", ".join(bad)))
    outside = [
        f"{n} = {x:g} outside [{a:g}, {b:g}]" for n, x, a, b in zip(names, q0, lo, hi, strict=True) if not a <= x <= b
    ]
    checks.append(Check("start configuration", not outside, "inside the limits" if not outside else "; ".join(outside)))
    robot = Robot.from_description(desc)
    rng = np.random.default_rng(seed)
    configs = _configurations(desc, q0, rng)
    worst = {f: 0.0 for f in JACOBIAN_FRAMES}
    for q in configs:
        for frame in JACOBIAN_FRAMES:
            J, J_fd = robot.jacobian(q, frame), _fd_jacobian(robot, q, frame)
            worst[frame] = max(worst[frame], float(np.abs(J - J_fd).max() / max(np.abs(J).max(), 1e-9)))
    for frame, err in worst.items():
        ok = err <= JACOBIAN_TOL
        checks.append(Check(f"Jacobian ({frame})", ok, f"against finite differences: {err:.1e} relative"))
    model = load_plant(desc)  # a plant MuJoCo refuses stops here, before any process starts
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, WRIST_SITE)
    err_x = 0.0
    for q in configs:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        T = robot.forward_kinematics(q)
        e_pos = float(np.abs(data.site_xpos[site] - T[:3, 3]).max())
        e_rot = float(np.abs(data.site_xmat[site].reshape(3, 3) - T[:3, :3]).max())
        err_x = max(err_x, e_pos, e_rot)
    checks.append(
        Check("tool pose", err_x <= KINEMATICS_TOL, f"against the plant's: {err_x:.1e} (m and rotation entries)")
    )
    if not desc.has_dynamics:
        checks.append(Check("dynamics", True, "not compared: the description has no dynamics (kinematics only)"))
        return checks
    err_A = err_b = 0.0
    at_A = at_b = q0
    for q in configs:
        qd = rng.uniform(-1.0, 1.0, robot.dof)
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        A = robot.inertia(q)
        e = float(np.abs(M - A).max() / max(np.abs(A).max(), 1e-9))
        if e > err_A:
            err_A, at_A = e, q
        b = robot.coriolis(q, qd) @ qd + robot.gravity(q)
        e = float(np.abs(data.qfrc_bias - b).max() / max(np.abs(b).max(), 1e-9))
        if e > err_b:
            err_b, at_b = e, q
    checks.append(
        Check("inertia A", err_A <= DYNAMICS_TOL, f"against the plant's: {err_A:.1e} relative (worst at q={_q(at_A)})")
    )
    checks.append(
        Check(
            "bias C qd + g", err_b <= DYNAMICS_TOL, f"against the plant's: {err_b:.1e} relative (worst at q={_q(at_b)})"
        )
    )
    g, lim = np.abs(robot.gravity(q0)), desc.torque_limits()
    over = [f"{n} needs {x:.1f} of {m:g} N m" for n, x, m in zip(names, g, lim, strict=True) if not x < m]
    checks.append(
        Check("gravity at the start", not over, "holdable within the torque limits" if not over else "; ".join(over))
    )
    return checks


def _q(q: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.3f}" for x in q) + "]"


def check_plan_rates(cfg: dict[str, Any], desc: RobotDescription) -> None:
    """A joint plan within each joint's speed and acceleration limits (its sampled peaks); ConfigError
    naming ``td.trajectory.segment_s`` otherwise. (A Cartesian plan's joint rates depend on the arm's
    inverse kinematics along the path: the task-space contract's.)"""
    traj = cfg["td"]["trajectory"]
    if traj["space"] != "joint":
        return
    v, a = make_trajectory(run_sections(cfg).td.trajectory).peak_rates(per_segment=200)
    names = desc.joint_names()
    for what, peaks, limits, unit in (
        ("speed", v, desc.velocity_limits(), "/s"),
        ("acceleration", a, desc.acceleration_limits(), "/s²"),
    ):
        over = [i for i in range(desc.dof) if peaks[i] > limits[i] * (1 + 1e-9)]
        if over:
            i = over[0]
            raise ConfigError(
                "td.trajectory.segment_s",
                f"the plan takes {names[i]} to {peaks[i]:.3g}{unit} of {what}, beyond its limit {limits[i]:.3g}{unit}"
                f" ({desc.name}'s description): give its segments more time",
            )


#: A Cartesian plan is followed by inverse kinematics every this long [s] of it.
CARTESIAN_PLAN_STEP_S = 0.02


def check_cartesian_plan(cfg: dict[str, Any], desc: RobotDescription) -> None:
    """A Cartesian plan followed by the arm: its pose every :data:`CARTESIAN_PLAN_STEP_S` solved by
    inverse kinematics, each seeded by the last from the start configuration. Each pose must be
    reachable, the joints within their limits, and the joint speeds and accelerations the path needs
    (finite differences of the solutions) within the description's limits: a path through or near a
    singularity needs joint speeds beyond them, and the control laws would chase it at their torque
    limits. ConfigError naming ``td.trajectory.waypoints`` otherwise. (For a redundant arm the
    solutions are one way of following the path; the executor's posture task may choose another.)"""
    sections = run_sections(cfg)
    traj = make_trajectory(sections.td.trajectory)
    if not isinstance(traj, CartesianTrajectory):
        return
    robot = Robot.load(cfg["robot"])
    kin = CzKinematics(robot, coordinate_system(robot, sections.td.C_z))
    q = np.asarray(with_start_configuration(cfg)["start_q"], dtype=float)
    lo, hi = desc.position_limits()
    names = desc.joint_names()
    dt = CARTESIAN_PLAN_STEP_S
    times = np.arange(0.0, traj.duration_s + dt, dt)
    path = np.zeros((len(times), desc.dof))
    key = "td.trajectory.waypoints"
    for k, t in enumerate(times):
        traj.sample(float(t))
        try:
            q = solve_ik(kin, traj.T, q, tol=1e-9)
        except KinematicsError:
            raise ConfigError(
                key,
                f"the plan's pose at {t:.2f} s is out of {desc.name}'s reach "
                "(or at a singularity, where its inverse kinematics does not converge)",
            ) from None
        out = np.flatnonzero((q < lo) | (q > hi))
        if out.size:
            i = int(out[0])
            raise ConfigError(key, f"at {t:.2f} s the plan takes {names[i]} to {q[i]:.3g}, outside its limits")
        path[k] = q
    v = np.diff(path, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    for what, rates, limits, unit in (
        ("speed", v, desc.velocity_limits(), "/s"),
        ("acceleration", a, desc.acceleration_limits(), "/s²"),
    ):
        over = np.argwhere(np.abs(rates) > limits * (1 + 1e-9))
        if over.size:
            k, i = (int(x) for x in over[0])
            raise ConfigError(
                key,
                f"at {times[k]:.2f} s the plan needs {names[i]} at {abs(rates[k, i]):.3g}{unit} of {what}, beyond "
                f"its limit {limits[i]:.3g}{unit}: the path passes a singularity, or it is too fast",
            )


def check_before_the_first_torque(cfg: dict[str, Any], desc: RobotDescription | None = None) -> None:
    """The plan against the robot's rate limits (a Cartesian plan through the arm's inverse kinematics),
    then the robot's self-test (ConfigError, exit 2, on the first failed check)."""
    desc = desc or RobotDescription.load(cfg["robot"])
    cfg = with_start_configuration(cfg)  # (once: for a Cartesian plan an inverse-kinematics solve)
    check_plan_rates(cfg, desc)
    check_cartesian_plan(cfg, desc)
    if not cfg.get("robot_check", True):
        return
    q0 = np.asarray(cfg["start_q"], dtype=float)
    failed = [c for c in run_checks(desc, q0) if not c.ok]
    if failed:
        c = failed[0]
        raise ConfigError(
            "robot",
            f"{desc.name} failed its self-test before the first torque: {c.name}: {c.detail}"
            + (f" (and {len(failed) - 1} more: nasrem robot check)" if len(failed) > 1 else "")
            + "; robot_check: false skips it",
        )


def cmd_robot_check(args: argparse.Namespace) -> int:
    robot: Any = args.robot
    if args.base_link or args.tip_link:
        if Path(args.robot).suffix.lower() not in (".urdf", ".xml", ".mjcf"):
            option = "--tip-link" if args.tip_link else "--base-link"
            raise ConfigError(option, f"chooses the chain of a URDF or MJCF file; {args.robot} is not one")
        robot = {"file": args.robot, "base_link": args.base_link, "tip_link": args.tip_link}
    desc = RobotDescription.load(robot)
    print(f"{desc.name}: {desc.dof} joints ({', '.join(desc.joint_names())})")
    for note in desc.notes:
        print(f"  note: {note}")
    checks = run_checks(desc)
    for c in checks:
        print(f"  {'ok  ' if c.ok else 'FAIL'} {c.name}: {c.detail}")
    failed = [c for c in checks if not c.ok]
    if failed:
        print(f"nasrem robot check: {len(failed)} check(s) failed", file=sys.stderr)
        return 2
    return 0
