"""Operator inputs shaped before job assignment: a rate and acceleration limiter on z_0 in C_o.

A key press of ``nasrem teleop`` moves the device's target by ``--step`` at once; passed on as it is,
the set point jumps with zero rate and acceleration and a Cartesian law answers the jump at the torque
limit (four 10 cm presses: 113 saturated cycles). :class:`InputShaper` turns the device's target into
a set point z_0 that reaches it as fast as the limits allow, with a consistent ż_0 and z̈_0: per
component, the speed toward the target is the largest from which it can still stop there,
v* = sign(e) min(v_max, √(2 a_max |e|)) (its discrete-time form), and the acceleration moves the
speed toward v* within a_max.
No process code; no allocation per step.
"""

from __future__ import annotations

import numpy as np


class InputShaper:
    """Per component: |ż| ≤ ``v_max``, |z̈| ≤ ``a_max``, and z → the target without overshoot (module docstring).

    Args:
        v_max, a_max: per component limits ([m/s | rad/s], [m/s² | rad/s²]; joint units in a joint C_o).
        dt: the step [s] (the input device's period).
    """

    def __init__(self, v_max: np.ndarray, a_max: np.ndarray, dt: float) -> None:
        self.v_max = np.asarray(v_max, dtype=float).copy()
        self.a_max = np.asarray(a_max, dtype=float).copy()
        self.dt = float(dt)
        n = self.v_max.size
        self.pos = np.zeros(n)
        self.vel = np.zeros(n)
        self.acc = np.zeros(n)
        self._e = np.zeros(n)
        self._v = np.zeros(n)

    def reset(self, pos: np.ndarray) -> None:
        """At rest at ``pos``."""
        self.pos[:] = pos
        self.vel[:] = 0.0
        self.acc[:] = 0.0

    def step(self, target: np.ndarray) -> None:
        """One period toward ``target``: ``pos``, ``vel``, ``acc`` are the shaped z_0, ż_0, z̈_0."""
        dt, e, v = self.dt, self._e, self._v
        np.subtract(target, self.pos, out=e)
        # v* = sign(e) min(v_max, a dt (√(1/4 + 2|e| / (a dt²)) - 1/2)): the speed from which, braking at
        # a_max step by step, the set point stops on the target (the discrete √(2 a |e|))
        adt = self.a_max * dt
        np.abs(e, out=v)
        v *= 2.0 / (adt * dt)
        v += 0.25
        np.sqrt(v, out=v)
        v -= 0.5
        v *= adt
        np.minimum(v, self.v_max, out=v)
        v *= np.sign(e)
        # z̈ toward v* within a_max; then z̈ that would pass the target in this step is cut to land on it
        np.subtract(v, self.vel, out=self.acc)
        self.acc /= dt
        np.clip(self.acc, -self.a_max, self.a_max, out=self.acc)
        self.vel += self.acc * dt
        self.pos += self.vel * dt
        landed = np.abs(target - self.pos) <= 0.5 * self.a_max * dt * dt
        slow = np.abs(self.vel) <= self.a_max * dt
        done = landed & slow
        if done.any():
            self.pos[done] = np.asarray(target)[done]
            self.vel[done] = 0.0
            self.acc[done] = 0.0
