"""Job assignment (§2.4.1): whose set point the executor tracks, the planner's, the operator's or a blend.

With Op_algorithm ``autonomous`` the set point is the planner's. In teleoperation the operator's set
point (``op.setpoint``, in C_o) replaces it in the C_o directions R_o selects; in shared control it is
blended in by ``operator.shared_weight``. The operator's parameters (``op.params``: Op_algorithm, C_o's
frames, R_o, the weight) are taken as they change; a C_o whose frames differ from C_z's is mapped by
composition (:mod:`nasrem.td.operator_mapping`); one in the other space than the plan's (a joint C_o on
a Cartesian plan, a world C_o on a joint plan) through the world model's kinematics and inverse at the
set point (:mod:`nasrem.td.space_mapping`: on a joint plan, the operator's pose in the directions R_o
selects, the plan's in the others, followed by inverse kinematics, and that joint set point then taken
or blended as a joint C_o's is).
In teleoperation TD's task is what the operator commands, and the directions R_o leaves free are the
world model's redundancy resolution: the selected rows go to ``td.params``' task rows.
"""

from __future__ import annotations

import numpy as np

from nasrem.config.sections import KinematicsConfig, OperatorConfig
from nasrem.gds.views import LatestValue
from nasrem.interfaces.vocabulary import CZ_KINDS, CZ_NAMES, OP_ALGORITHMS, ForcePhase
from nasrem.td.executor import ServoInputs
from nasrem.td.force_task import ForceTask
from nasrem.td.operator_mapping import OperatorMapping
from nasrem.td.space_mapping import CartesianToJoint, JointToCartesian
from nasrem.wm.kinematics import CoordinateSystem
from nasrem.wm.representations import so3_exp, so3_log
from nasrem.wm.robot import Robot

AUTONOMOUS = OP_ALGORITHMS["autonomous"]
TELEOPERATION = OP_ALGORITHMS["teleoperation"]


class _Target:
    """A Cartesian set point (T_d, ẋ_d, ẍ_d) to blend into: the plan's, in C_o (on a joint plan)."""

    def __init__(self, T: np.ndarray, xd: np.ndarray, xdd: np.ndarray) -> None:
        self.T_d, self.xd_d, self.xdd_d = T, xd, xdd


class JobAssignment:
    """The operator's side of job assignment, applied to the executor's inputs after planning.

    Args:
        params: ``op.params`` (the operator's parameters).
        setpoint: ``op.setpoint`` (z_0, ż_0, z̈_0, f_0 in C_o).
        operator: the configured ``operator`` section (until ``op.params`` says otherwise).
        inputs: the executor's inputs, whose set point is assigned in place.
        joint_space: whether the plan is in joint space.
        robot, inverse: the arm's model and ``wm.kinematics`` (for a C_o in the other space).
    """

    def __init__(
        self,
        params: LatestValue,
        setpoint: LatestValue,
        operator: OperatorConfig,
        inputs: ServoInputs,
        joint_space: bool,
        robot: Robot,
        inverse: KinematicsConfig,
    ) -> None:
        self.params = params
        self.setpoint = setpoint
        self.inputs = inputs
        self.joint_space = joint_space
        self.robot = robot
        self.damping = inverse
        self.to_joints: CartesianToJoint | None = None  # a Cartesian C_o on a joint plan
        self.to_cartesian: JointToCartesian | None = None  # a joint C_o on a Cartesian plan
        self._cz: CoordinateSystem | None = None
        self.op_algorithm = OP_ALGORITHMS[operator.algorithm]
        self.shared_weight = operator.shared_weight
        #: The C_z rows TD's task holds (td.params): all, except in teleoperation with R_o leaving some free.
        self.task_rows = np.ones(6, dtype=bool)
        #: The C_o directions the operator commands (R_o).
        self.op_rows = np.ones(6, dtype=bool)
        self.co_to_cz = OperatorMapping()  # C_o → C_z (identity until op.params says otherwise)
        self._co_frames: tuple[np.ndarray, np.ndarray] | None = None
        self._cz_frames = (np.eye(4), np.eye(4))
        self._blend_R = np.eye(3)

    @property
    def autonomous(self) -> bool:
        return self.op_algorithm == AUTONOMOUS

    def set_cz(self, cz: CoordinateSystem) -> None:
        """C_z (at start and at a run-time change): the operator's set point maps into it anew."""
        self._cz_frames = (cz.T_w, cz.T_ee)
        self._cz = cz
        if self._co_frames is not None:
            self.co_to_cz.set_frames(*self._co_frames, cz.T_w, cz.T_ee)
        if self.to_cartesian is not None:
            self.to_cartesian.set_coordinates(cz)

    def take_parameters(self) -> bool:
        """Take new operator parameters, if any; True when TD's task rows changed (``td.params`` to publish)."""
        if not self.params.poll():
            return False
        op = self.params.value
        self.op_algorithm = int(op["op_algorithm"])
        self.shared_weight = float(op["shared_weight"])
        rows = np.diag(op["R_o"]) > 0.5
        rows_now = rows if self.op_algorithm == TELEOPERATION else np.ones(6, dtype=bool)
        changed = not np.array_equal(rows_now, self.task_rows)
        self.task_rows = rows_now
        self.op_rows = rows
        self._co_frames = (op["T_w"].copy(), op["T_ee"].copy())
        self.co_to_cz.set_frames(*self._co_frames, *self._cz_frames)
        self._set_space_mapping(int(op["c_o_kind"]))
        return changed

    def _set_space_mapping(self, c_o_kind: int) -> None:
        """The joint ↔ Cartesian mapping C_o and the plan need (none when they share a space)."""
        joint_co = c_o_kind == CZ_KINDS["joint"]
        self.to_joints = self.to_cartesian = None
        if self.joint_space and not joint_co:
            assert self._co_frames is not None
            co = CoordinateSystem(CZ_NAMES[c_o_kind], *self._co_frames)
            self.to_joints = CartesianToJoint(self.robot, co, self.damping.w0, self.damping.lambda_max)
        elif not self.joint_space and joint_co and self._cz is not None:
            self.to_cartesian = JointToCartesian(self.robot, self._cz)

    def _active_setpoint(self) -> np.ndarray | None:
        """The operator's set point when the operator gives one (not autonomous, and active)."""
        if self.op_algorithm == AUTONOMOUS:
            return None
        self.setpoint.poll()
        if not self.setpoint.published or not bool(self.setpoint.value["active"]):
            return None
        return self.setpoint.value

    def operator_press(self, n: np.ndarray) -> float | None:
        """The operator's press force along n [N] from f_0 (C_o axes, which are C_z's here), or None in
        autonomous operation or while the operator's set point is not active."""
        o = self._active_setpoint()
        return None if o is None else float(n @ o["f_0"][:3])

    def assign(self, force_task: object | None) -> None:
        """Teleoperation: the operator's set point replaces the planner's; shared: a blend of both by the
        weight, in the C_o directions R_o selects. During the autonomous force task (shared control) the
        task owns the force direction and the operator's share moves the tool across it."""
        o = self._active_setpoint()
        if o is None:
            return
        x = self.inputs
        w = 1.0 if self.op_algorithm == TELEOPERATION else self.shared_weight
        if self.joint_space and self.to_joints is not None:
            self._assign_through_ik(o, w)
            return
        if self.joint_space:
            x.q_d += w * (o["q_0"] - x.q_d)
            x.qd_d += w * (o["qd_0"] - x.qd_d)
            x.qdd_d += w * (o["qdd_0"] - x.qdd_d)
            return
        T_0, xd_0, xdd_0 = o["T_0"], o["xd_0"], o["xdd_0"]
        if self.to_cartesian is not None:  # a joint C_o: its set point as a tool pose in C_z
            c = self.to_cartesian
            c.map(o["q_0"], o["qd_0"], o["qdd_0"])
            T_0, xd_0, xdd_0 = c.T, c.xd, c.xdd
        self._blend_cartesian(x, T_0, xd_0, xdd_0, w, force_task, mapped=self.to_cartesian is None)

    def _assign_through_ik(self, o: np.ndarray, w: float) -> None:
        """A Cartesian C_o on a joint plan: the operator's pose in the directions R_o selects (the plan's in
        the others) followed in joint space (nasrem.td.space_mapping), then replacing the plan's set point
        (teleoperation) or blended with it by the weight w (shared), as a joint C_o's."""
        x, m = self.inputs, self.to_joints
        assert m is not None
        m.plan_in_co(x.q_d, x.qd_d, x.qdd_d)
        target = _Target(m.T_plan, m.xd_plan, m.xdd_plan)
        self._blend_cartesian(target, o["T_0"], o["xd_0"], o["xdd_0"], 1.0, None, mapped=False)
        m.map(target.T_d, target.xd_d, target.xdd_d, x.q_d, x.qd_d, x.qdd_d)
        x.q_d += w * (m.q - x.q_d)
        x.qd_d += w * (m.qd - x.qd_d)
        x.qdd_d += w * (m.qdd - x.qdd_d)

    def _blend_cartesian(
        self,
        x: ServoInputs | _Target,
        T_0: np.ndarray,
        xd_0: np.ndarray,
        xdd_0: np.ndarray,
        w: float,
        force_task: object | None,
        mapped: bool,
    ) -> None:
        """The operator's Cartesian set point blended into x's by the weight w in the selected directions;
        ``mapped``: composed from C_o's frames into C_z's first where they differ."""
        sel = self.op_rows.astype(float) * w
        m = self.co_to_cz
        if mapped and not m.identity:  # C_o's frames differ from C_z's: composed (nasrem.td.operator_mapping)
            m.map(T_0, xd_0, xdd_0)
            x.T_d[:3, 3] += m.selection(sel[:3]) @ (m.T[:3, 3] - x.T_d[:3, 3])
            x.xd_d[:3] += m.P @ (m.xd[:3] - x.xd_d[:3])
            x.xdd_d[:3] += m.P @ (m.xdd[:3] - x.xdd_d[:3])
            rot = m.selection(sel[3:])
            x.xd_d[3:] += rot @ (m.xd[3:] - x.xd_d[3:])
            x.xdd_d[3:] += rot @ (m.xdd[3:] - x.xdd_d[3:])
            self._blend_orientation(x, float(sel[3:].max()), m.T[:3, :3])
            return
        if isinstance(force_task, ForceTask) and force_task.phase != ForcePhase.NONE:
            n = force_task.p.direction
            pairs = ((x.T_d[:3, 3], T_0[:3, 3]), (x.xd_d[:3], xd_0[:3]), (x.xdd_d[:3], xdd_0[:3]))
            for mine, theirs in pairs:
                delta = sel[:3] * (theirs - mine)
                mine += delta - n * float(n @ delta)
            x.xd_d[3:] += sel[3:] * (xd_0[3:] - x.xd_d[3:])
            x.xdd_d[3:] += sel[3:] * (xdd_0[3:] - x.xdd_d[3:])
        else:
            x.T_d[:3, 3] += sel[:3] * (T_0[:3, 3] - x.T_d[:3, 3])
            x.xd_d += sel * (xd_0 - x.xd_d)
            x.xdd_d += sel * (xdd_0 - x.xdd_d)
        self._blend_orientation(x, float(sel[3:].max()), T_0[:3, :3])

    def _blend_orientation(self, x: ServoInputs | _Target, w_rot: float, R_op: np.ndarray) -> None:
        """The fraction ``w_rot`` of the rotation from the planner's orientation to the operator's."""
        if w_rot == 0.0:
            return
        R_plan = x.T_d[:3, :3]
        self._blend_R[:] = so3_exp(w_rot * so3_log(R_op @ R_plan.T)) @ R_plan
        x.T_d[:3, :3] = self._blend_R
