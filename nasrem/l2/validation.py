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

import itertools
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from nasrem.config.sections import ForceConfig, L2Config, PlantConfig, RobotSource
from nasrem.description.mjcf import MjcfOptions, load_plant
from nasrem.errors import KinematicsError
from nasrem.interfaces.vocabulary import MAX_COMMAND_POINTS
from nasrem.td.force_task import APPROACH_RAMP_S, ForceTaskParams, pack_segment
from nasrem.td.planner import QUINTIC_PEAK_ACCEL, QUINTIC_PEAK_SPEED, Overlap, _PiecewiseQuintic, blend_overlap_s
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics, solve_ik
from nasrem.wm.representations import so3_exp, so3_log
from nasrem.wm.robot import Robot

#: The path is checked every this long [s] of it.
SAMPLE_S = 0.01
#: A MOVE_POSE line is solved at this spacing in time [s] (at most MAX_COMMAND_POINTS - 1 segments).
POSE_STEP_S = 0.05
#: A force segment's lines are solved at this spacing [m].
FORCE_STEP_M = 0.005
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
    """An accepted motion: joint points (the first is the start) and segment durations [s]; for a
    Cartesian plan also the tool's line from ``T_start`` to ``T_goal`` (4x4, C_z = world) in
    ``duration_s``; for a force segment its packed ``td.force`` values (``force``) from ``T_start``."""

    points: np.ndarray
    durations: np.ndarray
    T_start: np.ndarray | None = None
    T_goal: np.ndarray | None = None
    duration_s: float = 0.0
    force: np.ndarray | None = None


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

    def move_pose(
        self,
        start: np.ndarray,
        T_goal: np.ndarray,
        frame: str,
        duration_s: float,
        speed: float,
        T_start: np.ndarray | None = None,
    ) -> Checked:
        """The straight line from the tool pose at ``start`` (or ``T_start``, a Cartesian plan's end,
        ``start`` then only seeding the inverse kinematics) to ``T_goal`` (world frame, or relative to
        the tool's pose at the start for ``frame == "tool"``), as joint points by inverse kinematics."""
        start, T0 = self._start(start, T_start)
        T1 = T0 @ T_goal if frame == "tool" else np.asarray(T_goal, dtype=float)
        try:
            q_goal = solve_ik(self.kin, T1, start)
        except KinematicsError as exc:
            raise Rejected(f"the pose goal is out of reach ({exc})") from None
        self._in_limits(q_goal, "the goal's joint solution")
        T = duration_s if duration_s > 0 else self.duration_for(q_goal - start, speed)
        n_seg = int(min(MAX_COMMAND_POINTS - 1, max(2, math.ceil(T / POSE_STEP_S))))
        tau = np.arange(1, n_seg + 1) / n_seg
        sigmas = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)  # rest to rest along the line
        points = self._line(T0, T1, start, sigmas, "the line to the pose")
        checked = self.check(np.array(points), np.full(n_seg, T / n_seg))
        return Checked(checked.points, checked.durations, T0, T1, T)

    def force_segment(self, start: np.ndarray, T_start: np.ndarray, values: dict[str, Any]) -> Checked:
        """A force segment (``values``: its validated ``td.force``) from the tool pose ``T_start``
        (``start`` seeds the inverse kinematics): every pose it may take is reachable within the joint
        limits and clear of the arm itself and of the environment, except the tool's own contact with
        the environment, which the segment is for. The contact may come anywhere along the approach, so
        the slide and the retract are checked from both ends of it (no contact at once, and contact
        only at the end of the travel, ``max_penetration_m`` on)."""
        p = ForceTaskParams.from_config(ForceConfig(**values))
        start, T0 = self._start(start, T_start)
        n = p.direction
        reach = n * (p.approach_max_travel_m + p.max_penetration_m)
        # each phase's peak tool speed [m/s] and acceleration [m/s²]: the approach's ramp-in, the quintics
        approach = (p.approach_speed_m_s, p.approach_speed_m_s * QUINTIC_PEAK_SPEED / APPROACH_RAMP_S)
        slide_d, back_d = float(np.linalg.norm(p.slide_m)), p.retract_m
        slide = (QUINTIC_PEAK_SPEED * slide_d / p.slide_s, QUINTIC_PEAK_ACCEL * slide_d / p.slide_s**2)
        retract = (QUINTIC_PEAK_SPEED * back_d / p.retract_s, QUINTIC_PEAK_ACCEL * back_d / p.retract_s**2)
        back = -n * back_d
        # the tool's corners (from T_start) and each leg's rates, for the deepest and the earliest contact
        deepest = [np.zeros(3), reach, reach + p.slide_m, reach + p.slide_m + back], [approach, slide, retract]
        earliest = [np.zeros(3), p.slide_m, p.slide_m + back], [slide, retract]
        for (corners, leg_rates), contact in ((deepest, "deepest"), (earliest, "earliest")):
            what = f"the force segment (contact {contact})"
            q = start
            for (a, b), rates in zip(itertools.pairwise(corners), leg_rates, strict=True):
                Ta, Tb = T0.copy(), T0.copy()
                Ta[:3, 3] += a
                Tb[:3, 3] += b
                d = float(np.linalg.norm(b - a))
                u = (b - a) / d if d > 0.0 else np.zeros(3)
                steps = max(2, math.ceil(d / FORCE_STEP_M))
                sigmas = np.arange(1, steps + 1) / steps
                points = self._line(Ta, Tb, q, sigmas, what)
                for sigma, q in zip(sigmas, points[1:], strict=True):
                    where = f"{what} at {100 * sigma:.0f} % of the way"
                    self._in_limits(q, where)
                    self._check_rates(q, u, rates, where)
                    hit = self._collision.first_contact(q, tool_contact=True) if self._collision else None
                    if hit is not None:
                        raise Rejected(f"{where}: {hit}")
        return Checked(np.array([start]), np.zeros(0), T0, None, 0.0, pack_segment(values))

    def _check_rates(self, q: np.ndarray, u: np.ndarray, rates: tuple[float, float], what: str) -> None:
        """The joint rates of the tool's peak speed [m/s] and acceleration [m/s²] (``rates``) along the
        unit direction ``u`` at ``q``, through the Jacobian's pseudo-inverse (θ̇ = J⁺ ż; the J̇ θ̇ term is
        left out: these are slow moves), within the velocity and acceleration limits."""
        self.kin.update(q, np.zeros(self.dof))
        J_pinv = np.linalg.pinv(self.kin.J)
        for rate, limit, unit in ((rates[0], self.v_max, "/s"), (rates[1], self.a_max, "/s²")):
            joint = np.abs(J_pinv[:, :3] @ (u * rate))
            over = np.flatnonzero(joint > limit * (1 + 1e-9))
            if over.size:
                j = int(over[0])
                kind = "velocity" if unit == "/s" else "acceleration"
                raise Rejected(f"{what}: joint {j + 1} at {joint[j]:.3g}{unit}, over its {kind} limit {limit[j]:.3g}")

    def _start(self, start: np.ndarray, T_start: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The joint start and the tool pose there: FK of ``start``, or ``T_start`` solved from it."""
        start = np.asarray(start, dtype=float)
        if T_start is None:
            return start, self.kin.update_pose(start).copy()
        T0 = np.asarray(T_start, dtype=float)
        try:
            return solve_ik(self.kin, T0, start, tol=IK_TOLERANCE), T0.copy()
        except KinematicsError as exc:
            raise Rejected(f"the plan's end pose has no joint solution near the last one ({exc})") from None

    def _line(
        self, T0: np.ndarray, T1: np.ndarray, start: np.ndarray, sigmas: np.ndarray, what: str
    ) -> list[np.ndarray]:
        """Joint points of the straight line T0 → T1 at the shares ``sigmas`` of the way (position
        linear, orientation about one axis), each solved from the one before; the first is ``start``."""
        rot = so3_log(T1[:3, :3] @ T0[:3, :3].T)
        points = [np.asarray(start, dtype=float)]
        Tk = np.eye(4)
        for sigma in sigmas:
            Tk[:3, 3] = T0[:3, 3] + sigma * (T1[:3, 3] - T0[:3, 3])
            Tk[:3, :3] = so3_exp(sigma * rot) @ T0[:3, :3]
            try:
                q = solve_ik(self.kin, Tk, points[-1], tol=IK_TOLERANCE)
            except KinematicsError:
                raise Rejected(f"{what} leaves the workspace at {100 * sigma:.0f} % of the way") from None
            if np.abs(q - points[-1]).max() > IK_MAX_STEP:
                raise Rejected(f"{what} passes a singularity at {100 * sigma:.0f} % of the way")
            points.append(q)
        return points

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
        # The tool: the geoms of the last joint's body and of the bodies below it (its contact with the
        # environment is what a force segment is for).
        last = int(m.jnt_bodyid[robot.dof - 1])
        self._tool = {g for g in moving if _below(m, int(m.geom_bodyid[g]), last)}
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

    def first_contact(self, q: np.ndarray, tool_contact: bool = False) -> str | None:
        """The first pair closer than the margin at ``q``, said in words; None when clear.
        ``tool_contact``: the tool's pairs with the environment are allowed."""
        self._set(q)
        for a, b in self.pairs:
            if tool_contact and a in self._tool and int(self.model.geom_bodyid[b]) == 0:
                continue
            d = self._distance(a, b)
            if d <= self.margin:
                margin = f"margin {self.margin * 1e3:.0f} mm"
                return f"{self._name(a)} comes within {d * 1e3:.0f} mm of {self._name(b)} ({margin})"
        return None


def _below(m: mujoco.MjModel, body: int, ancestor: int) -> bool:
    """Whether ``body`` is ``ancestor`` or lies below it in the kinematic tree."""
    while body > 0:
        if body == ancestor:
            return True
        body = int(m.body_parentid[body])
    return False
