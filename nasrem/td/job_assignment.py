"""Job assignment (§2.4.1): whose set point the executor tracks, the planner's, the operator's or a blend.

With Op_algorithm ``autonomous`` the set point is the planner's. In teleoperation the operator's set
point (``op.setpoint``, in C_o) replaces it in the C_o directions R_o selects; in shared control it is
blended in by ``operator.shared_weight``. The operator's parameters (``op.params``: Op_algorithm, C_o's
frames, R_o, the weight) are taken as they change; a C_o whose frames differ from C_z's is mapped by
composition (:mod:`nasrem.td.operator_mapping`). In teleoperation TD's task is what the operator
commands, and the directions R_o leaves free are the world model's redundancy resolution: the
selected rows go to ``td.params``' task rows.
"""

from __future__ import annotations

import numpy as np

from nasrem.config.sections import OperatorConfig
from nasrem.gds.views import LatestValue
from nasrem.interfaces.vocabulary import OP_ALGORITHMS, ForcePhase
from nasrem.td.executor import ServoInputs
from nasrem.td.force_task import ForceTask
from nasrem.td.operator_mapping import OperatorMapping
from nasrem.wm.kinematics import CoordinateSystem
from nasrem.wm.representations import so3_exp, so3_log

AUTONOMOUS = OP_ALGORITHMS["autonomous"]
TELEOPERATION = OP_ALGORITHMS["teleoperation"]


class JobAssignment:
    """The operator's side of job assignment, applied to the executor's inputs after planning.

    Args:
        params: ``op.params`` (the operator's parameters).
        setpoint: ``op.setpoint`` (z_0, ż_0, z̈_0, f_0 in C_o).
        operator: the configured ``operator`` section (until ``op.params`` says otherwise).
        inputs: the executor's inputs, whose set point is assigned in place.
        joint_space: whether the plan, and so C_o, is in joint space.
    """

    def __init__(
        self,
        params: LatestValue,
        setpoint: LatestValue,
        operator: OperatorConfig,
        inputs: ServoInputs,
        joint_space: bool,
    ) -> None:
        self.params = params
        self.setpoint = setpoint
        self.inputs = inputs
        self.joint_space = joint_space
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
        if self._co_frames is not None:
            self.co_to_cz.set_frames(*self._co_frames, cz.T_w, cz.T_ee)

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
        return changed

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
        if self.joint_space:
            x.q_d += w * (o["q_0"] - x.q_d)
            x.qd_d += w * (o["qd_0"] - x.qd_d)
            x.qdd_d += w * (o["qdd_0"] - x.qdd_d)
            return
        sel = self.op_rows.astype(float) * w
        m = self.co_to_cz
        if not m.identity:  # C_o's frames differ from C_z's: composed (nasrem.td.operator_mapping)
            m.map(o["T_0"], o["xd_0"], o["xdd_0"])
            x.T_d[:3, 3] += m.selection(sel[:3]) @ (m.T[:3, 3] - x.T_d[:3, 3])
            x.xd_d[:3] += m.P @ (m.xd[:3] - x.xd_d[:3])
            x.xdd_d[:3] += m.P @ (m.xdd[:3] - x.xdd_d[:3])
            rot = m.selection(sel[3:])
            x.xd_d[3:] += rot @ (m.xd[3:] - x.xd_d[3:])
            x.xdd_d[3:] += rot @ (m.xdd[3:] - x.xdd_d[3:])
            self._blend_orientation(float(sel[3:].max()), m.T[:3, :3])
            return
        if isinstance(force_task, ForceTask) and force_task.phase != ForcePhase.NONE:
            n = force_task.p.direction
            pairs = ((x.T_d[:3, 3], o["T_0"][:3, 3]), (x.xd_d[:3], o["xd_0"][:3]), (x.xdd_d[:3], o["xdd_0"][:3]))
            for mine, theirs in pairs:
                delta = sel[:3] * (theirs - mine)
                mine += delta - n * float(n @ delta)
            x.xd_d[3:] += sel[3:] * (o["xd_0"][3:] - x.xd_d[3:])
            x.xdd_d[3:] += sel[3:] * (o["xdd_0"][3:] - x.xdd_d[3:])
        else:
            x.T_d[:3, 3] += sel[:3] * (o["T_0"][:3, 3] - x.T_d[:3, 3])
            x.xd_d += sel * (o["xd_0"] - x.xd_d)
            x.xdd_d += sel * (o["xdd_0"] - x.xdd_d)
        self._blend_orientation(float(sel[3:].max()), o["T_0"][:3, :3])

    def _blend_orientation(self, w_rot: float, R_op: np.ndarray) -> None:
        """The fraction ``w_rot`` of the rotation from the planner's orientation to the operator's."""
        if w_rot == 0.0:
            return
        x = self.inputs
        R_plan = x.T_d[:3, :3]
        self._blend_R[:] = so3_exp(w_rot * so3_log(R_op @ R_plan.T)) @ R_plan
        x.T_d[:3, :3] = self._blend_R
