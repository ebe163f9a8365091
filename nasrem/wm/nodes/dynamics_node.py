"""WM dynamics support every ``wm.dynamics.period_s`` (§4.2, §4.1.2, fig. 5, fig. 7, fig. 8).

From SP's newest joint state: A (with rotor inertia), C (b = C θ̇), g and the friction model's torque;
τ_model at TD's newest set point when feedforward control is active; A′ = Λ, b′ = μ, g′ = p, J̄ and the
null-space torque projector in C_z when operational-space control is active. Published on
``wm.dynamics`` with the tick of the state they were computed from, so the executor knows their age.

With ``wm.payload.estimate`` (adaptive-control support, §2.4.3): the payload's mass and centre of mass
from every servo sample since the last period in the executor's history ``hist.servo`` (SP's θ, θ̇ and the
τ_act the executor sent; never the plant's true state), see :class:`nasrem.wm.payload.PayloadRegressorFilter`.
With ``wm.payload.adapt`` the terms are computed with the estimated payload once the estimate is confident
(:class:`nasrem.wm.payload.PayloadAdaptation`), the estimator keeping the nominal model.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from nasrem.config.nodes import DynamicsNodeConfig
from nasrem.gds.status import Status
from nasrem.gds.views import LatestValue
from nasrem.initial import coordinate_system
from nasrem.interfaces.vocabulary import SUPPORT_OPSPACE, SUPPORT_TAU_MODEL, Mode, supports_for
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input
from nasrem.wm.dynamics import DynamicsSupport
from nasrem.wm.kinematics import CoordinateSystem
from nasrem.wm.nodes.common import cz_from_params, robot_for_cz
from nasrem.wm.opspace import OperationalSpaceSupport
from nasrem.wm.payload import PayloadAdaptation, PayloadEstimator, PayloadRegressorFilter
from nasrem.wm.robot import Robot


class DynamicsNode(Node):
    name = "dynamics"
    Config = DynamicsNodeConfig

    @classmethod
    def declare(cls, config: DynamicsNodeConfig) -> Ports:
        """SP's state and TD's set point and parameters of the tick; the coordinator's activation as of
        the tick before; with payload estimation, the executor's history up to the tick."""
        inputs = [Input("sp.joint_state", 0), Input("td.setpoint", 0), Input("td.params", 0), Input("wm.activation", 1)]
        if config.wm.payload.estimate:
            inputs.append(Input("hist.servo", 0))
        return Ports(inputs=inputs, outputs=["wm.dynamics"])

    def configure(self, ctx: NodeContext) -> None:
        cfg: DynamicsNodeConfig = ctx.config
        self.robot_source = cfg.robot
        self.robot = Robot.load(cfg.robot)
        p = cfg.wm.payload
        # adaptive control: the terms from a model of their own that carries the payload taken
        self.adaptation = PayloadAdaptation(p.adapt_min_updates, p.adapt_max_mass_std_kg) if p.adapt else None
        if self.adaptation is not None:
            adapted = Robot(pin.Model(self.robot.model), self.robot.description)
            self.adaptation.attach(adapted.model)
            self.dyn = DynamicsSupport(adapted)
        else:
            self.dyn = DynamicsSupport(self.robot)
        self.state = LatestValue(ctx.reader("sp.joint_state"))
        self.setpoint = LatestValue(ctx.reader("td.setpoint"))
        self.params = LatestValue(ctx.reader("td.params"))
        self.activation = LatestValue(ctx.reader("wm.activation"))
        self.out = ctx.writer("wm.dynamics")
        self.active = 0
        # Adaptive-control support (§2.4.3): τ_act and SP's θ, θ̇ of every servo sample since the last
        # period, from the executor's history (TD → WM), feed a recursive least-squares payload estimate.
        self.payload: PayloadEstimator | None = None
        if p.estimate:  # (its filter below the dynamics period's Nyquist rate: checked by validation)
            self.payload = PayloadEstimator(self.robot, forgetting=p.forgetting, estimate_inertia=False)
            self.servo_hist = ctx.ring_reader("hist.servo", start="now")
            self.servo_buf = self.servo_hist.new_buffer(256)
            self.payload_filter = PayloadRegressorFilter(
                self.robot, cfg.servo.period_s, p.filter_hz, max_block=len(self.servo_buf)
            )
            self._last_src = -2  # the newest sample fed to the filter (-2: none)
        self.opspace: OperationalSpaceSupport | None = None
        self._build_opspace(coordinate_system(self.robot, cfg.td.C_z))
        # The terms at the initial configuration, before the first cycle: the executor has a g(θ) to
        # hold the arm with from its first cycle on, instead of holding with g = 0 until we run.
        self.active = supports_for(cfg.td.servo_algorithm, len(cfg.obstacles))
        q0 = np.array(cfg.start_q, dtype=float)
        self._compute(q0, np.zeros_like(q0), -1)

    def _build_opspace(self, cz: CoordinateSystem) -> None:
        """Operational space in C_z: a model whose world is the C_z reference and whose tool is T_ee."""
        if cz.kind == "joint":
            self.opspace = None
            return
        reference = "world" if cz.kind == "world" else "end_effector"
        robot = robot_for_cz(self.robot_source, cz)
        if self.adaptation is not None:
            if self.opspace is not None:
                self.adaptation.detach(self.opspace.model)
            self.adaptation.attach(robot.model)
        self.opspace = OperationalSpaceSupport(robot, frame="tool", reference=reference)

    def _estimate_payload(self, v: Any) -> None:
        """Feed the filter every servo sample since the last period, then one RLS step from its newest
        filtered regressor (see :class:`nasrem.wm.payload.PayloadRegressorFilter`)."""
        n, lost = self.servo_hist.read_new(self.servo_buf)
        if self.payload is None or n == 0:
            return
        w = self.servo_buf[:n]
        # A break in the samples restarts the filter: a sample the executor did not run its control law
        # on (holds and switches are not the motion the model explains), or a gap in the sample ticks
        # (lost samples, a missed servo cycle), across which θ̇ differences are not θ̈.
        src = w["src_tick"]
        fresh = np.empty(n, dtype=bool)
        fresh[0] = lost == 0 and src[0] == self._last_src + 1
        np.equal(np.diff(src), 1, out=fresh[1:])
        running = w["mode"] == Mode.RUNNING
        self._last_src = int(src[-1])
        start = 0
        if not (fresh.all() and running.all()):
            self.payload_filter.reset()
            last_gap = int(np.flatnonzero(~fresh)[-1]) if not fresh.all() else 0
            last_stop = int(np.flatnonzero(~running)[-1]) + 1 if not running.all() else 0
            start = max(last_gap, last_stop)
        w = w[start:]
        if len(w) and self.payload_filter.add(w["q"], w["qd"], w["tau"]):
            self.payload.update_regressor(self.payload_filter.Y, self.payload_filter.y)
            v["payload_mass_kg"] = self.payload.mass_kg
            v["payload_com_m"][:] = self.payload.com_m
            if self.adaptation is not None:
                self.adaptation.offer(self.payload)  # (the next period's terms carry it)

    def cycle(self, tick: int, t_ns: int) -> None:
        if self.params.poll():
            self._build_opspace(cz_from_params(self.robot, self.params.value))
        if self.activation.poll():
            self.active = int(self.activation.value["active"])
        self.state.poll()
        if not self.state.published:
            return
        s = self.state.value
        self._compute(s["q"], s["qd"], int(s["src_tick"]))

    def _compute(self, q: np.ndarray, qd: np.ndarray, src_tick: int) -> None:
        """Every term the active algorithm needs at (θ, θ̇), published for sample ``src_tick``."""
        dyn = self.dyn
        dyn.update(q, qd)
        v = self.out.value
        v["src_tick"] = src_tick
        v["q"][:] = q
        v["A"][:] = dyn.A
        v["C"][:] = dyn.C
        v["g"][:] = dyn.g
        v["friction"][:] = dyn.friction
        if self.active & SUPPORT_TAU_MODEL and (self.setpoint.poll() or self.setpoint.published):
            sp = self.setpoint.value
            dyn.compute_tau_model(sp["q_d"], sp["qd_d"], sp["qdd_d"])
            v["tau_model"][:] = dyn.tau_model
            v["setpoint_tick"] = sp["tick"]
        status = Status.OK
        ops = self.opspace
        if self.active & SUPPORT_OPSPACE and ops is not None:
            ops.update(q, qd)
            v["Lambda"][:] = ops.Lambda
            v["mu"][:] = ops.mu
            v["p"][:] = ops.p
            v["J_bar"][:] = ops.J_bar
            v["N_T"][:] = ops.N_T
            v["opspace_valid"] = True
            if ops.sigma_min < ops.singular_threshold:
                status = Status.SINGULAR
        else:
            v["opspace_valid"] = False
        if self.adaptation is not None:
            v["payload_in_model_kg"] = self.adaptation.mass_kg
        if self.payload is not None and src_tick >= 0:
            self._estimate_payload(v)
        self.out.publish(src_tick, status)
