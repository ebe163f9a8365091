"""WM kinematics support at the servo rate (§4.1, fig. 5): z, ż, wrench, Jacobian and inverse in C_z.

Every servo tick, from SP's newest joint state (and wrist wrench, turned into the wrench the tool exerts on
the environment at C_z's tool point, its own weight removed: :mod:`nasrem.wm.contact_wrench`): the tool pose
and twist in the C_z
that Task Decomposition selected (``td.params``), the 6xN Jacobian in C_z, the singularity-robust
inverse with its damping λ and manipulability, and the null-space projector (when the coordinator
activated the inverse), published on ``wm.kinematics``. Status ``SINGULAR`` while the inverse is damped.
"""

from __future__ import annotations

import numpy as np

from nasrem.config.nodes import KinematicsNodeConfig
from nasrem.gds.status import Status
from nasrem.gds.views import FieldViews, LatestValue
from nasrem.initial import coordinate_system
from nasrem.interfaces.vocabulary import CZ_KINDS, SUPPORT_INVERSE, uses_kinematics
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input
from nasrem.wm.contact_wrench import ContactWrench
from nasrem.wm.inverses import BlockTriangularInverse, InverseSupport
from nasrem.wm.kinematics import CzKinematics
from nasrem.wm.nodes.common import cz_from_params
from nasrem.wm.robot import Robot


class KinematicsNode(Node):
    name = "kinematics"
    Config = KinematicsNodeConfig

    @classmethod
    def declare(cls, config: KinematicsNodeConfig) -> Ports:
        """SP's state and wrench of the tick, and the coordinator's activation as of the tick before.
        Where the executor's command uses the kinematics (a Cartesian law or plan) it runs before the
        executor, woken by SP's state, and takes TD's C_z as of the tick before; else after it, woken by
        its command, with TD's C_z of the same tick (for the history's x)."""
        first = uses_kinematics(config.td.servo_algorithm, config.td.cartesian_plan)
        return Ports(
            inputs=[
                Input("sp.joint_state", 0),
                Input("sp.wrist", 0),
                Input("td.params", 1 if first else 0),
                Input("wm.activation", 1),
            ],
            outputs=["wm.kinematics"],
            release_on_publish=["wm.kinematics"],
            wake_on=["sp.joint_state" if first else "td.command"],
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: KinematicsNodeConfig = ctx.config
        self.robot = Robot.load(cfg.robot)
        self.state = LatestValue(ctx.reader("sp.joint_state"))
        self.wrist = LatestValue(ctx.reader("sp.wrist"))
        self.params = LatestValue(ctx.reader("td.params"))
        self.activation = LatestValue(ctx.reader("wm.activation"))
        self.out = ctx.writer("wm.kinematics")
        # Views of the fields made once: indexing a structured value by name builds a view each time.
        self._state = FieldViews(self.state.value)
        self._wrist = FieldViews(self.wrist.value)
        self._out = FieldViews(self.out.value)
        # T, J, J_inv and N are computed straight into the record's fields (nothing copied per cycle).
        v = self._out
        self.kin = CzKinematics(self.robot, coordinate_system(self.robot, cfg.td.C_z), out_T=v.T, out_J=v.J)
        self._out.cz_kind[...] = CZ_KINDS[self.kin.cz.kind]  # rewritten only when C_z changes
        self._set_z_dot_views()
        self._wrench_in_record = False  # the record's wrench fields hold a valid wrench (else zeros)
        # SP reports the wrench in the wrist sensor's frame; C_z's wrench is the tool's on the environment.
        self.contact = ContactWrench(self.robot, self.kin.cz.T_ee)
        self._wrench_point = np.zeros(6)
        self.damping = k = cfg.wm.kinematics
        self.inverse = self._full_inverse()
        # wm.kinematics.inverse block_triangular (a spherical wrist, checked by validation): J⁻¹ from the
        # wrist-centre Jacobian where the arm is away from singularities, with the tool's lever r from the
        # wrist centre (constant in the tool frame; rotated into J's axes every cycle).
        self.block: BlockTriangularInverse | None = None
        if k.inverse == "block_triangular":
            self.block = BlockTriangularInverse(w0=k.w0)
            self._lever_tool = np.zeros(3)
            self._lever = np.zeros(3)
            self._set_lever()
        self.active = SUPPORT_INVERSE
        self.last_src = -2
        self.rows = np.ones(6, dtype=bool)
        self.all_rows = True
        self.J_task = np.zeros((6, self.robot.dof))
        # The terms at the initial configuration, before the first cycle (the executor starts with them).
        q0 = np.array(cfg.start_q, dtype=float)
        self._compute(q0, np.zeros_like(q0), None, -1)

    def _full_inverse(self) -> InverseSupport:
        """The inverse of all six task rows, computed into the record's J_inv and N."""
        k, v = self.damping, self._out
        return InverseSupport(6, self.robot.dof, w0=k.w0, lambda_max=k.lambda_max, out_J_inv=v.J_inv, out_N=v.N)

    def _set_z_dot_views(self) -> None:
        """The record's ż and the first (up to six) entries of C_z's ż, as views made once per C_z
        (set_coordinates sizes ż anew: N for joint, 6 for the Cartesian systems)."""
        n6 = min(6, self.kin.z_dot.shape[0])
        self._z_dot_out, self._z_dot_in = self._out.z_dot[:n6], self.kin.z_dot[:n6]

    def _set_lever(self) -> None:
        """The tool point's offset from the wrist centre, in tool axes [m], for the tool of C_z."""
        desc = self.robot.description
        assert desc is not None, "validation refuses block_triangular without a spherical wrist"
        centre = desc.wrist_centre()
        assert centre is not None, "validation refuses block_triangular without a spherical wrist"
        X = desc.link_in_joint(desc.dof - 1) @ self.kin.cz.T_ee
        self._lever_tool[:] = X[:3, :3].T @ (X[:3, 3] - centre)

    def _set_rows(self, rows: np.ndarray) -> None:
        """The task rows TD holds (teleoperation with R_o leaving directions free): the inverse and the
        null-space projector are those of the selected rows, so the free directions and the redundancy
        are resolved together in the null space (§2.2, §5.2)."""
        if not rows.any() or np.array_equal(rows, self.rows):
            return
        self.rows = rows.copy()
        self.all_rows = bool(rows.all())
        k = self.damping
        if self.all_rows:
            self.inverse = self._full_inverse()
        else:
            self.inverse = InverseSupport(int(rows.sum()), self.robot.dof, w0=k.w0, lambda_max=k.lambda_max)
        self.J_task = np.zeros((int(rows.sum()), self.robot.dof))

    def cycle(self, tick: int, t_ns: int) -> None:
        if self.params.poll():
            self.kin.set_coordinates(cz_from_params(self.robot, self.params.value))
            self.contact.set_tool_point(self.kin.cz.T_ee)
            if self.block is not None:
                self._set_lever()
            self._out.cz_kind[...] = CZ_KINDS[self.kin.cz.kind]
            self._set_z_dot_views()
            self._set_rows(self.params.value["task_rows"].astype(bool))
        if self.activation.poll():
            self.active = int(self.activation.value["active"])
        if not self.state.poll():
            return
        s = self._state
        src = int(s.src_tick)
        if src == self.last_src:
            return
        self.last_src = src
        self.wrist.poll()
        wrench = self._wrist.wrench if self.wrist.published and bool(self._wrist.valid) else None
        self._compute(s.q, s.qd, wrench, src)

    def _block_inverse(self, kin: CzKinematics) -> bool:
        """The block-triangular J⁻¹ into ``self.block`` (False near a singularity: the damped one then)."""
        assert self.block is not None
        if kin.cz.kind == "end_effector":  # J in tool axes
            self._lever[:] = self._lever_tool
        else:  # J in the reference frame's axes, as the tool's orientation T is
            np.matmul(kin.T[:3, :3], self._lever_tool, out=self._lever)
        return self.block.update(kin.J, self._lever)

    def _compute(self, q: np.ndarray, qd: np.ndarray, wrench_sensor: np.ndarray | None, src: int) -> None:
        """z, ż, J, the inverse and the wrench at (θ, θ̇), published for sample ``src``."""
        kin = self.kin
        kin.update(q, qd)
        wrench = None
        if wrench_sensor is not None:
            wrench = self.contact.compute(wrench_sensor, kin.T_world[:3, :3], out=self._wrench_point)
            kin.wrench_in_cz(wrench, out=kin.wrench)
        v = self._out
        v.src_tick[...] = src
        v.q[...] = q
        self._z_dot_out[...] = self._z_dot_in
        status = Status.OK  # (T and J are in the record already)
        if self.active & SUPPORT_INVERSE:
            inv: InverseSupport | BlockTriangularInverse = self.inverse
            if self.all_rows and self.block is not None and self._block_inverse(kin):
                inv = self.block
                v.J_inv[...] = inv.J_inv
                v.N[...] = inv.N
            elif self.all_rows:
                self.inverse.update(kin.J)  # (into the record's J_inv and N)
            else:
                np.compress(self.rows, kin.J, axis=0, out=self.J_task)
                self.inverse.update(self.J_task)
                v.J_inv[...] = 0.0
                v.J_inv[:, self.rows] = self.inverse.J_inv
                v.N[...] = inv.N
            v.manipulability[...] = inv.w
            v.damping[...] = inv.lam
            if inv.lam > 0.0:
                status = Status.SINGULAR
        if wrench is not None:
            v.wrench[...] = kin.wrench
            v.wrench_valid[...] = True
            self._wrench_in_record = True
        elif self._wrench_in_record:
            v.wrench[...] = 0.0
            v.wrench_valid[...] = False
            self._wrench_in_record = False
        self.out.publish(src, status)
