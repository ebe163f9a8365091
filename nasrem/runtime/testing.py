"""Small reference nodes that exercise the runtime itself (tests, benchmarks, soak fault injection).

They do deterministic float math on upstream data, nothing robotic. The *chain* is four processes::

    src  (every tick)        x_k = x_{k-1} + dt (-0.5 x_{k-1} + u_{k-1}) + 0.01 sin(0.37 k + i)
    filt (every tick)        y_k = 0.9 y_{k-1} + 0.1 tanh(x_k)
    slow (every P ticks)     z   = 0.5 z + 0.5 y_k^2                      (phase 1)
    ctl  (every tick)        u_k = -2 y_k + 0.3 z

``src`` stands in for the arm: it computes tick k from ``ctl``'s command of tick k-1 (lag 1) and
appends every state to the ``src.history`` ring. Its lockstep inputs are declared in
:func:`chain_specs`; two lockstep runs give bit-identical histories.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from nasrem.errors import ConfigError
from nasrem.gds.layout import Layout, RecordSpec, RingSpec
from nasrem.gds.status import Status
from nasrem.runtime.node import Node, NodeContext
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input, Schedule
from nasrem.runtime.spec import NodeSpec, RestartPolicy

N = 4
VEC = np.dtype([("v", "<f8", (N,)), ("tick", "<i8")])
HISTORY = np.dtype([("x", "<f8", (N,)), ("u", "<f8", (N,)), ("tick", "<i8")])


def chain_layout(history_capacity: int = 4096) -> Layout:
    """Records of the chain plus the ``src.history`` ring."""
    return Layout(
        records=[
            RecordSpec("src.state", VEC, "src", "x [1] of tick"),
            RecordSpec("filt.out", VEC, "filt", "y [1] of tick"),
            RecordSpec("slow.out", VEC, "slow", "z [1] of the last slow tick"),
            RecordSpec("ctl.cmd", VEC, "ctl", "u [1] of tick"),
        ],
        rings=[RingSpec("src.history", HISTORY, history_capacity, "src", "x and the u used, every tick")],
    )


def chain_specs(
    period_ns: int = 1_000_000,
    slow_period_ticks: int = 4,
    wake_on: bool = False,
    policy: RestartPolicy | None = None,
    release_on_publish: bool = False,
) -> list[NodeSpec]:
    """The four chain nodes; ``wake_on`` makes each stage wake on its upstream record (real time);
    ``release_on_publish``: each node declares its ports, its one record released on publish
    (lockstep readers start on it, :mod:`nasrem.runtime.lockstep`)."""
    pol = RestartPolicy() if policy is None else policy
    mod = "nasrem.runtime.testing"

    def spec(
        name: str, cls: str, period: int, phase: int, wake: tuple[str, ...], inputs: tuple[Input, ...]
    ) -> NodeSpec:
        outputs = {"src": ["src.state", "src.history"], "filt": ["filt.out"], "slow": ["slow.out"], "ctl": ["ctl.cmd"]}[
            name
        ]
        ports = Ports(inputs, outputs=outputs, release_on_publish=outputs[:1]) if release_on_publish else None
        return NodeSpec(
            name, f"{mod}:{cls}", {}, Schedule(period, phase, wake if wake_on else (), inputs), pol, ports=ports
        )

    return [
        spec("src", "ChainSource", period_ns, 0, (), (Input("ctl.cmd", 1),)),
        spec("filt", "ChainFilter", period_ns, 0, ("src.state",), (Input("src.state", 0),)),
        spec("slow", "ChainSlow", slow_period_ticks * period_ns, period_ns, (), (Input("filt.out", 0),)),
        spec("ctl", "ChainController", period_ns, 0, ("filt.out",), (Input("filt.out", 0), Input("slow.out", 0))),
    ]


class ChainSource(Node):
    """The arm stand-in: integrates x with the last command, publishes it, appends the history."""

    def configure(self, ctx: NodeContext) -> None:
        self.cmd = ctx.reader("ctl.cmd")
        self.cmd_v = self.cmd.new_value()
        self.out = ctx.writer("src.state")
        self.hist = ctx.ring_writer("src.history")
        self.sample = self.hist.new_sample()
        self.x = np.linspace(0.1, 0.4, N)
        self.phase = np.arange(N, dtype=np.float64)
        self.tmp = np.zeros(N)
        self.dt = 1e-3

    def cycle(self, tick: int, t_ns: int) -> None:
        self.cmd.read(self.cmd_v)
        u = self.cmd_v["v"]
        x, tmp = self.x, self.tmp
        np.multiply(x, -0.5, out=tmp)
        np.add(tmp, u, out=tmp)
        np.multiply(tmp, self.dt, out=tmp)
        np.add(x, tmp, out=x)
        np.add(self.phase, 0.37 * tick, out=tmp)
        np.sin(tmp, out=tmp)
        np.multiply(tmp, 0.01, out=tmp)
        np.add(x, tmp, out=x)
        v = self.out.value
        v["v"] = x
        v["tick"] = tick
        self.out.publish(tick, Status.OK, t_ns)
        s = self.sample
        s["x"] = x
        s["u"] = u
        s["tick"] = tick
        self.hist.append(s)


class ChainFilter(Node):
    """y = 0.9 y + 0.1 tanh(x)."""

    def configure(self, ctx: NodeContext) -> None:
        self.inp = ctx.reader("src.state")
        self.inp_v = self.inp.new_value()
        self.out = ctx.writer("filt.out")
        self.y = np.zeros(N)
        self.tmp = np.zeros(N)

    def cycle(self, tick: int, t_ns: int) -> None:
        self.inp.read(self.inp_v)
        np.tanh(self.inp_v["v"], out=self.tmp)
        np.multiply(self.tmp, 0.1, out=self.tmp)
        np.multiply(self.y, 0.9, out=self.y)
        np.add(self.y, self.tmp, out=self.y)
        v = self.out.value
        v["v"] = self.y
        v["tick"] = tick
        self.out.publish(tick, Status.OK, t_ns)


class ChainSlow(Node):
    """z = 0.5 z + 0.5 y², at a slower period."""

    def configure(self, ctx: NodeContext) -> None:
        self.inp = ctx.reader("filt.out")
        self.inp_v = self.inp.new_value()
        self.out = ctx.writer("slow.out")
        self.z = np.zeros(N)
        self.tmp = np.zeros(N)

    def cycle(self, tick: int, t_ns: int) -> None:
        self.inp.read(self.inp_v)
        np.multiply(self.inp_v["v"], self.inp_v["v"], out=self.tmp)
        np.add(self.z, self.tmp, out=self.z)
        np.multiply(self.z, 0.5, out=self.z)
        v = self.out.value
        v["v"] = self.z
        v["tick"] = tick
        self.out.publish(tick, Status.OK, t_ns)


class ChainController(Node):
    """u = -2 y + 0.3 z."""

    def configure(self, ctx: NodeContext) -> None:
        self.y = ctx.reader("filt.out")
        self.y_v = self.y.new_value()
        self.z = ctx.reader("slow.out")
        self.z_v = self.z.new_value()
        self.out = ctx.writer("ctl.cmd")
        self.u = np.zeros(N)
        self.tmp = np.zeros(N)

    def cycle(self, tick: int, t_ns: int) -> None:
        self.y.read(self.y_v)
        self.z.read(self.z_v)
        np.multiply(self.y_v["v"], -2.0, out=self.u)
        np.multiply(self.z_v["v"], 0.3, out=self.tmp)
        np.add(self.u, self.tmp, out=self.u)
        v = self.out.value
        v["v"] = self.u
        v["tick"] = tick
        self.out.publish(tick, Status.OK, t_ns)


class TickCounter(Node):
    """Publishes its tick into record ``config["record"]`` (dtype :data:`VEC`); optional faults.

    Config: ``record`` (required); ``fault`` one of ``"raise"``, ``"exit"``, ``"hang"``, ``"kill"``
    at tick ``fault_tick`` (counted from the node's first cycle) on its first life only
    (``ctx.restarts == 0``), to test supervision; ``publishes`` per cycle (default 1).
    """

    def configure(self, ctx: NodeContext) -> None:
        record = ctx.config.get("record")
        if not isinstance(record, str):
            raise ConfigError(f"nodes.{self.name}.config.record", "a record name is required")
        self.out = ctx.writer(record)
        fault = ctx.config.get("fault")
        if fault not in (None, "raise", "exit", "hang", "kill", "configure"):
            raise ConfigError(f"nodes.{self.name}.config.fault", f"{fault!r} is not raise/exit/hang/kill")
        if fault == "configure" and ctx.restarts == 0:
            raise ConfigError(f"nodes.{self.name}.config.fault", "configure fault injected")
        self.fault = fault if ctx.restarts == 0 else None
        self.fault_tick = int(ctx.config.get("fault_tick", 10))
        self.publishes = int(ctx.config.get("publishes", 1))
        self.count = 0

    def cycle(self, tick: int, t_ns: int) -> None:
        self.count += 1
        if self.fault is not None and self.count >= self.fault_tick:
            if self.fault == "raise":
                raise RuntimeError("injected fault")
            if self.fault == "exit":
                os._exit(7)
            if self.fault == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            if self.fault == "hang":
                while True:
                    time.sleep(1.0)
        v = self.out.value
        v["v"] = float(tick)
        v["tick"] = tick
        for _ in range(self.publishes):
            self.out.publish(tick, Status.OK, t_ns)
