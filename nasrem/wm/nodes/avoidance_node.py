"""WM local obstacle avoidance (§4.3, §2.3): τ_avd from Level 2's obstacle parameters.

Level 2 (Prim) publishes spheres with their constants η, ρ0 on ``l2.obstacles``; this support computes
Khatib's FIRAS avoidance torque τ_avd = Σ J_pᵀ Λ_p f* over sample points along every link, at the
dynamics rate, and publishes it with the distance to the nearest obstacle on ``wm.avoidance``.
"""

from __future__ import annotations

import math

import numpy as np

from nasrem.config.nodes import AvoidanceNodeConfig
from nasrem.gds.status import Status
from nasrem.gds.views import LatestValue
from nasrem.interfaces.vocabulary import SUPPORT_AVOIDANCE
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input
from nasrem.wm.avoidance import ObstacleAvoidance, Sphere
from nasrem.wm.robot import Robot


class AvoidanceNode(Node):
    name = "avoidance"
    Config = AvoidanceNodeConfig

    @classmethod
    def declare(cls, config: AvoidanceNodeConfig) -> Ports:
        """SP's state and Level 2's obstacles of the tick; the coordinator's activation as of the tick before."""
        return Ports(
            inputs=[Input("sp.joint_state", 0), Input("l2.obstacles", 0), Input("wm.activation", 1)],
            outputs=["wm.avoidance"],
        )

    def configure(self, ctx: NodeContext) -> None:
        cfg: AvoidanceNodeConfig = ctx.config
        self.robot = Robot.load(cfg.robot)
        self.points_per_link = cfg.wm.avoidance.points_per_link
        self.state = LatestValue(ctx.reader("sp.joint_state"))
        self.obstacles = LatestValue(ctx.reader("l2.obstacles"))
        self.activation = LatestValue(ctx.reader("wm.activation"))
        self.out = ctx.writer("wm.avoidance")
        self.fields: list[ObstacleAvoidance] = []
        self._shape: tuple[tuple[float, float, float], ...] | None = None
        self.tau = np.zeros(self.robot.dof)
        self.active = SUPPORT_AVOIDANCE

    def _set_obstacles(self) -> None:
        """One FIRAS field per sphere (each sphere has its own η and ρ0); when only the centres moved
        (Level 2 moving an obstacle), the fields are kept and their spheres moved."""
        ob = self.obstacles.value
        n = int(ob["count"])
        shape = tuple((float(ob["radius"][i]), float(ob["eta"][i]), float(ob["rho0"][i])) for i in range(n))
        if shape != self._shape:
            self._shape = shape
            self.fields = [
                ObstacleAvoidance(
                    self.robot,
                    [Sphere(tuple(ob["center"][i]), shape[i][0])],
                    eta=shape[i][1],
                    rho0_m=shape[i][2],
                    points_per_link=self.points_per_link,
                )
                for i in range(n)
            ]
            return
        for i, f in enumerate(self.fields):
            f.set_obstacles([Sphere(tuple(ob["center"][i]), shape[i][0])])

    def cycle(self, tick: int, t_ns: int) -> None:
        if self.obstacles.poll():
            self._set_obstacles()
        if self.activation.poll():
            self.active = int(self.activation.value["active"])
        self.state.poll()
        if not self.state.published:
            return
        s = self.state.value
        v = self.out.value
        self.tau[:] = 0.0
        d_min, link, point = math.inf, 0, np.zeros(3)
        if self.active & SUPPORT_AVOIDANCE:
            for f in self.fields:
                self.tau += f.compute(s["q"])
                if f.min_distance_m < d_min:
                    d_min, link, point = f.min_distance_m, f.closest_link, f.closest_point_m
        v["src_tick"] = s["src_tick"]
        v["tau_avd"][:] = self.tau
        v["min_distance_m"] = d_min
        v["closest_link"] = link
        v["closest_point"][:] = point
        self.out.publish(
            int(s["src_tick"]),
            Status.OK if self.fields else Status.DISABLED,
        )
