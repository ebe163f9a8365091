"""Checking a Level-2 motion command before it is accepted: nothing accepted may drive the arm into its
limits, into itself or into the plant's environment.

A command becomes the joint points and segment durations the executor will plan through
(:class:`~nasrem.td.command_plan.CommandPlan`, the same quintic segments), and that exact path is
checked, sampled every ``SAMPLE_S`` of it:

- joint limits, at the goal and along the path (the quintics between points can overshoot a point);
- velocity and acceleration limits of the description (``velocity_limit``, ``acceleration_limit``);
- torque: the rigid-body torque the path needs, τ = A(θ) θ̈ + C(θ, θ̇) θ̇ + g(θ) (Pinocchio's RNEA,
  plus friction), within ``torque_fraction`` of each joint's limit, so the control law keeps headroom;
- reachability of a Cartesian goal: the straight line to it (position linear, orientation about one
  axis, a quintic in time) solved by inverse kinematics point by point, each seeded by the last; a
  point the solver cannot reach, or a jump between two (a branch change near a singularity), refuses it;
- collision, on a scratch MuJoCo copy of the plant's world (the arm's capsules, the floor, the
  environment's objects): the signed distance of every pair that may collide (``mj_geomDistance``)
  stays above ``collision_margin_m``. Pairs of adjacent links, and pairs already closer than that at
  the start configuration (links that overlap by construction, e.g. the spherical wrist's), are left
  out, as an allowed-collision matrix does.

Units: joint positions [rad | m], durations [s], distances [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from nasrem.config.sections import L2Config, PlantConfig, RobotSource
from nasrem.description.mjcf import MjcfOptions, load_plant
from nasrem.errors import KinematicsError
from nasrem.interfaces.vocabulary import MAX_COMMAND_POINTS
from nasrem.td.planner import Overlap, _PiecewiseQuintic, blend_overlap_s
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics, solve_ik
from nasrem.wm.representations import so3_exp, so3_log
from nasrem.wm.robot import Robot

#: The path is checked every this long [s] of it.
SAMPLE_S = 0.01
#: A MOVE_POSE line is solved at this spacing in time [s] (at most MAX_COMMAND_POINTS - 1 segments).
POSE_STEP_S = 0.05
#: Inverse kinematics residual accepted on the line [m, rad], and the largest joint step between two of
#: its points [rad | m] (more is a branch change).
IK_TOLERANCE = 1e-6
IK_MAX_STEP = 0.25
#: The speed share of the limits a move without a duration or speed uses.
DEFAULT_SPEED = 0.5


class Rejected(Exception):
    """A command that cannot be accepted; the message says why (it is sent back as ``rejected: <why>``)."""


@dataclass(frozen=True)
class Checked:
    """An accepted motion: joint points (the first is the start) and segment durations [s]."""

    points: np.ndarray
    durations: np.ndarray


class CommandValidator:
    """The checks of the module docstring for one run: its robot, ``l2`` limits and the plant's world
    (``plant.environment``, the tool tip), with the arm standing at ``q_start`` [rad | m]."""

    def __init__(self, robot_source: RobotSource, l2: L2Config, plant: PlantConfig, q_start: np.ndarray) -> None:
        self.robot = robot = Robot.load(robot_source)
        self.dof = robot.dof
        desc = robot.description
        self.lower, self.upper = robot.lower, robot.upper
        self.v_max = desc.velocity_limits() if desc is not None else np.full(self.dof, 1.0)
        self.a_max = desc.acceleration_limits() if desc is not None else np.full(self.dof, 5.0)
        self.tau_max = robot.torque_limits * l2.torque_fraction
        self.has_dynamics = desc is not None and desc.has_dynamics
        self.limit_margin = l2.limit_margin
        self.margin_m = l2.collision_margin_m
        self.kin = CzKinematics(robot, CoordinateSystem.for_robot(robot, "world"))
        self._collision = _CollisionModel(robot, plant, q_start, self.margin_m) if desc is not None else None

    # ---- commands into checked paths ----------------------------------------------------------------
    def move_joints(self, start: np.ndarray, goal: np.ndarray, duration_s: float, speed: float) -> Checked:
        goal = np.asarray(goal, dtype=float)
        self._in_limits(goal, "the goal")
        T = duration_s if duration_s > 0 else self.duration_for(goal - start, speed)
        return self.check(np.vstack([start, goal]), np.array([T]))

    def waypoints(self, start: np.ndarray, points: np.ndarray, durations: np.ndarray) -> Checked:
        points = np.asarray(points, dtype=float)
        if len(points) + 1 > MAX_COMMAND_POINTS:
            raise Rejected(f"{len(points)} waypoints: at most {MAX_COMMAND_POINTS - 1}")
        if len(durations) != len(points) or np.any(~np.isfinite(durations)) or np.any(durations <= 0):
            raise Rejected("each waypoint needs a positive duration [s] of the segment to it")
        for i, p in enumerate(points):
            self._in_limits(p, f"waypoint {i}")
        return self.check(np.vstack([start, points]), np.asarray(durations, dtype=float))

    def move_pose(self, start: np.ndarray, T_goal: np.ndarray, frame: str, duration_s: float, speed: float) -> Checked:
        """The straight line from the tool pose at ``start`` to ``T_goal`` (world frame, or relative to
        the tool's pose at the start for ``frame == "tool"``), as joint points by inverse kinematics."""
        T0 = self.kin.update_pose(start).copy()
        T1 = T0 @ T_goal if frame == "tool" else np.asarray(T_goal, dtype=float)
        try:
            q_goal = solve_ik(self.kin, T1, start)
        except KinematicsError as exc:
            raise Rejected(f"the pose goal is out of reach ({exc})") from None
        self._in_limits(q_goal, "the goal's joint solution")
        T = duration_s if duration_s > 0 else self.duration_for(q_goal - start, speed)
        n_seg = int(min(MAX_COMMAND_POINTS - 1, max(2, math.ceil(T / POSE_STEP_S))))
        rot = so3_log(T1[:3, :3] @ T0[:3, :3].T)
        points = [np.asarray(start, dtype=float)]
        Tk = np.eye(4)
        for k in range(1, n_seg + 1):
            tau = k / n_seg
            sigma = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)  # rest to rest along the line
            Tk[:3, 3] = T0[:3, 3] + sigma * (T1[:3, 3] - T0[:3, 3])
            Tk[:3, :3] = so3_exp(sigma * rot) @ T0[:3, :3]
            try:
                q = solve_ik(self.kin, Tk, points[-1], tol=IK_TOLERANCE)
            except KinematicsError:
                raise Rejected(f"the line to the pose leaves the workspace at {100 * sigma:.0f} % of the way") from None
            if np.abs(q - points[-1]).max() > IK_MAX_STEP:
                raise Rejected(f"the line to the pose passes a singularity at {100 * sigma:.0f} % of the way")
            points.append(q)
        return self.check(np.array(points), np.full(n_seg, T / n_seg))

    def duration_for(self, delta: np.ndarray, speed: float) -> float:
        """The shortest rest-to-rest quintic over ``delta`` within ``speed`` of the velocity and
        acceleration limits (peak θ̇ = 1.875 Δ/T, peak θ̈ = 5.7735 Δ/T²)."""
        f = speed if speed > 0 else DEFAULT_SPEED
        if not 0 < f <= 1:
            raise Rejected(f"speed {speed}: a share of the limits in (0, 1]")
        d = np.abs(delta)
        T = max(float((1.875 * d / (f * self.v_max)).max()), float(np.sqrt(5.7735 * d / (f * self.a_max)).max()))
        return max(T, 0.1)

    # ---- the checks ---------------------------------------------------------------------------------
    def _in_limits(self, q: np.ndarray, what: str) -> None:
        if q.shape != (self.dof,) or not np.all(np.isfinite(q)):
            raise Rejected(f"{what}: expected {self.dof} finite joint values")
        lo, hi = self.lower + self.limit_margin, self.upper - self.limit_margin
        bad = np.flatnonzero((q < lo) | (q > hi))
        if bad.size:
            j = int(bad[0])
            raise Rejected(
                f"{what}: joint {j + 1} at {q[j]:.4g} is outside its limits "
                f"[{self.lower[j]:.4g}, {self.upper[j]:.4g}] (less a margin of {self.limit_margin:g})"
            )

    def check(self, points: np.ndarray, durations: np.ndarray) -> Checked:
        """The path through ``points`` with ``durations`` as the executor will plan it, sampled and
        checked against every limit and for collision; the Checked path, or Rejected."""
        if len(points) > MAX_COMMAND_POINTS:
            raise Rejected(f"{len(points)} points: at most {MAX_COMMAND_POINTS}")
        self._check_samples(_PiecewiseQuintic(points, durations, 0.0), "of the move")
        return Checked(points, durations)

    def check_blend(self, before: Checked, after: Checked) -> None:
        """The join of ``after`` to ``before`` without a stop at ``before``'s goal, as the executor plans
        it (:class:`~nasrem.td.planner.Overlap`), checked like a move (each was checked from and to rest:
        only the overlap differs); Rejected says why not."""
        first = _PiecewiseQuintic(before.points, before.durations, 0.0)
        t0 = float(first.t_knots[-1]) - blend_overlap_s(first, after.durations)
        overlap = Overlap(first, _PiecewiseQuintic(after.points, after.durations, t0))
        self._check_samples(overlap, "of the blend", t0)

    def _check_samples(self, path: _PiecewiseQuintic | Overlap, what: str, t_from: float = 0.0) -> None:
        """Every limit and collision along ``path`` sampled every SAMPLE_S from plan time ``t_from`` [s]
        (the times in the messages) to its end."""
        out = np.zeros((4, self.dof))
        q, qd, qdd = out[0], out[1], out[2]
        for t in np.arange(float(path.t_knots[0]), float(path.t_knots[-1]) + SAMPLE_S, SAMPLE_S):
            path.eval(float(t), *out)
            when = f"at {t - t_from:.2f} s {what}"
            self._in_limits(q, when)
            over = np.flatnonzero(np.abs(qd) > self.v_max * (1 + 1e-9))
            if over.size:
                j = int(over[0])
                raise Rejected(
                    f"{when}: joint {j + 1} at {abs(qd[j]):.3g}/s, over its velocity limit {self.v_max[j]:.3g}"
                )
            over = np.flatnonzero(np.abs(qdd) > self.a_max * (1 + 1e-9))
            if over.size:
                j = int(over[0])
                raise Rejected(
                    f"{when}: joint {j + 1} at {abs(qdd[j]):.3g}/s², over its acceleration limit {self.a_max[j]:.3g}"
                )
            if self.has_dynamics:
                tau = self.robot.inverse_dynamics(q, qd, qdd) + self.robot.friction(qd)
                over = np.flatnonzero(np.abs(tau) > self.tau_max)
                if over.size:
                    j = int(over[0])
                    raise Rejected(
                        f"{when}: joint {j + 1} needs {abs(tau[j]):.3g} N m, over {self.tau_max[j]:.3g} "
                        "(the share l2.torque_fraction of its limit)"
                    )
            if self._collision is not None:
                hit = self._collision.first_contact(q)
                if hit is not None:
                    raise Rejected(f"{when}: {hit}")


class _CollisionModel:
    """A scratch MuJoCo copy of the plant's world, and the geom pairs that may collide."""

    def __init__(self, robot: Robot, plant: PlantConfig, q_start: np.ndarray, margin_m: float) -> None:
        assert robot.description is not None
        self.model = m = load_plant(
            robot.description, MjcfOptions(environment=plant.environment, tool_tip_radius_m=plant.tool_tip_radius_m)
        )
        self.data = mujoco.MjData(m)
        self.margin = margin_m
        self._qadr = np.array([m.jnt_qposadr[j] for j in range(m.njnt)])[: robot.dof]
        moving = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
        still = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0]
        pairs = []
        for i, a in enumerate(moving):
            for b in moving[i + 1 :]:
                ba, bb = int(m.geom_bodyid[a]), int(m.geom_bodyid[b])
                if ba == bb or m.body_parentid[ba] == bb or m.body_parentid[bb] == ba:
                    continue
                pairs.append((a, b))
            pairs.extend((a, s) for s in still)
        # Pairs already within the margin at the start (overlapping by construction) are allowed.
        self._set(q_start)
        self.pairs = [(a, b) for a, b in pairs if self._distance(a, b) > margin_m]

    def _set(self, q: np.ndarray) -> None:
        self.data.qpos[self._qadr] = q
        mujoco.mj_kinematics(self.model, self.data)

    def _distance(self, a: int, b: int) -> float:
        return float(mujoco.mj_geomDistance(self.model, self.data, a, b, 1.0, None))

    def _name(self, g: int) -> str:
        m = self.model
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        if name:
            return name
        return f"a geom of {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) or 'the world'}"

    def first_contact(self, q: np.ndarray) -> str | None:
        """The first pair closer than the margin at ``q``, said in words; None when clear."""
        self._set(q)
        for a, b in self.pairs:
            d = self._distance(a, b)
            if d <= self.margin:
                margin = f"margin {self.margin * 1e3:.0f} mm"
                return f"{self._name(a)} comes within {d * 1e3:.0f} mm of {self._name(b)} ({margin})"
        return None
