"""Level 2 (Prim) World Modeling's stand-in (§2.3): it gives the servo level its obstacle parameters.

It publishes the configured spheres with their avoidance constants η and ρ0 on ``l2.obstacles``, moves
them when ``prim.obstacle_motion`` scripts it (a sinusoid per obstacle), and takes run-time changes
(``nasrem set obstacles=[...]``), answering each on ``l2.ack``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nasrem.config.nodes import PrimNodeConfig
from nasrem.config.sections import Obstacle, ObstacleMotion, RunSections
from nasrem.gds.status import Status
from nasrem.interfaces.vocabulary import MAX_OBSTACLES
from nasrem.requests import RequestInbox
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports


def write_obstacles(value: np.ndarray, obstacles: tuple[Obstacle, ...]) -> None:
    """Fill an ``l2.obstacles`` value from the config's obstacles."""
    value["count"] = min(len(obstacles), MAX_OBSTACLES)
    for i, s in enumerate(obstacles[:MAX_OBSTACLES]):
        value["center"][i] = s.center
        value["radius"][i] = s.radius
        value["eta"][i] = s.eta
        value["rho0"][i] = s.rho0


class PrimNode(Node):
    name = "prim"
    Config = PrimNodeConfig

    @classmethod
    def declare(cls, config: PrimNodeConfig) -> Ports:
        """Requests (``nasrem set obstacles=...``) come from outside the node set."""
        return Ports(watches=["cmd.request"], outputs=["l2.obstacles", "l2.ack"])

    def configure(self, ctx: NodeContext) -> None:
        cfg: PrimNodeConfig = ctx.config
        self.out = ctx.writer("l2.obstacles")
        self.inbox = RequestInbox(ctx, "l2.ack", cfg.document)
        self.base_ns = ctx.clock.base_period_ns
        self._set(cfg.obstacles)
        self.motion = self._motion_of(cfg.prim.obstacle_motion)
        self.out.publish(-1, Status.OK if self.obstacles else Status.DISABLED)

    def _set(self, obstacles: tuple[Obstacle, ...]) -> None:
        self.obstacles = obstacles
        self.centers = np.array([o.center for o in obstacles], dtype=float).reshape(-1, 3)
        write_obstacles(self.out.value, obstacles)

    @staticmethod
    def _motion_of(motion: tuple[ObstacleMotion, ...]) -> list[tuple[int, np.ndarray, float, float]]:
        """The scripted obstacle motion of ``prim.obstacle_motion`` (its indices checked by validation)."""
        return [(m.index, np.asarray(m.amplitude, dtype=float), m.period_s, m.start_s) for m in motion]

    def cycle(self, tick: int, t_ns: int) -> None:
        changed = False

        def apply(new: RunSections, key: str, value: Any) -> str:
            nonlocal changed
            self._set(new.obstacles)
            self.motion = self._motion_of(new.prim.obstacle_motion)
            changed = True
            return f"{key} applied: {len(self.obstacles)} obstacle(s)"

        self.inbox.serve(tick, apply)
        t = tick * self.base_ns * 1e-9
        v = self.out.value
        for idx, amp, period, start in self.motion:
            if t <= start:
                continue
            v["center"][idx] = self.centers[idx] + amp * math.sin(2 * math.pi * (t - start) / period)
            changed = True
        if changed:  # publish only what changed: readers rebuild their fields on every new value
            self.out.publish(tick, Status.OK if self.obstacles else Status.DISABLED)
