"""Picklable descriptions of the node processes a supervisor starts."""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass, field
from typing import Any

from nasrem.errors import ConfigError
from nasrem.runtime.ports import Ports
from nasrem.runtime.rt import RtOptions
from nasrem.runtime.schedule import Schedule

_FACTORY_RE = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class RestartPolicy:
    """What the supervisor does when a node process dies or hangs.

    Attributes:
        max_restarts: restarts allowed within any ``restart_window_s``; one more failure in that window
            is fatal (a crash loop). 0 = never restart.
        restart_window_s: the window the budget is counted over [s]; None: the whole run. A node that
            fails now and then over a long run is restarted every time; one that fails again and again
            stops the run.
        backoff_s: delay before the first restart of a window [s]; multiplied by ``backoff_factor`` for
            each further restart in the same window.
        backoff_factor: growth of the delay between successive restarts.
        hang_periods: a RUNNING node whose heartbeat is older than this many periods is hung...
        hang_min_s: ...but never sooner than this [s].
        lockstep_hang_s: in lockstep a node's heartbeat beats while it waits for its inputs, so only a
            single cycle can be long; it counts as hung after this long [s] (the run's speed is the
            host's, so the bound is far from any cycle's cost).
        startup_timeout_s: time to reach READY after the process starts [s].
    """

    max_restarts: int = 3
    restart_window_s: float | None = 60.0
    backoff_s: float = 0.2
    backoff_factor: float = 2.0
    hang_periods: int = 200
    hang_min_s: float = 1.0
    lockstep_hang_s: float = 30.0
    startup_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if self.max_restarts < 0 or self.backoff_s < 0 or self.backoff_factor < 1:
            raise ConfigError("restart", "max_restarts and backoff_s must be >= 0, backoff_factor >= 1")
        if self.restart_window_s is not None and not self.restart_window_s > 0:
            raise ConfigError("restart", f"restart_window_s must be > 0 or None, got {self.restart_window_s}")
        if self.hang_periods < 1 or self.hang_min_s <= 0 or self.startup_timeout_s <= 0:
            raise ConfigError("restart", "hang_periods >= 1, hang_min_s > 0, startup_timeout_s > 0")

    def hang_timeout_ns(self, period_ns: int, lockstep: bool) -> int:
        """Heartbeat age after which a node counts as hung [ns]."""
        if lockstep:
            return int(max(self.hang_min_s, self.lockstep_hang_s) * 1e9)
        return max(int(self.hang_min_s * 1e9), self.hang_periods * period_ns)

    def backoff_for(self, restart_index: int) -> float:
        """Delay before restart number ``restart_index`` (0-based) [s]."""
        return self.backoff_s * self.backoff_factor**restart_index


@dataclass(frozen=True)
class NodeSpec:
    """One node process: its name, how to build it, its config, schedule and policies.

    Attributes:
        name: process name; the layout's records written by this node name it as writer.
        factory: ``"package.module:callable"`` returning a :class:`~nasrem.runtime.node.Node`
            (a class or a function), imported in the child process.
        config: passed to ``configure`` as ``ctx.config`` (must be picklable; the node set's nodes get
            their ``Node.Config``, nasrem.config.nodes).
        schedule: period, phase, ``wake_on`` and lockstep inputs.
        restart_policy: what to do when the process dies or hangs.
        rt: real-time options of the process.
        ports: what the node declared (:meth:`~nasrem.runtime.node.Node.declare`); the runtime then hands
            it only those readers and writers. None: nothing is checked (the runtime's own test nodes).
    """

    name: str
    factory: str
    config: Any = field(default_factory=dict)
    schedule: Schedule = field(default_factory=lambda: Schedule(1_000_000))
    restart_policy: RestartPolicy = field(default_factory=RestartPolicy)
    rt: RtOptions = field(default_factory=RtOptions)
    ports: Ports | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name) or self.name == "supervisor":
            raise ConfigError("nodes", f"node name {self.name!r} must be an identifier other than 'supervisor'")
        if not isinstance(self.factory, str) or not _FACTORY_RE.match(self.factory):
            raise ConfigError(f"nodes.{self.name}.factory", f"{self.factory!r} is not 'module:callable'")
        if not isinstance(self.schedule, Schedule):
            raise ConfigError(f"nodes.{self.name}.schedule", f"{self.schedule!r} is not a Schedule")

    def resolve_factory(self) -> Any:
        """Import and return the factory callable (raises :class:`ConfigError` naming it)."""
        module_name, _, attr = self.factory.partition(":")
        try:
            obj: Any = importlib.import_module(module_name)
        except ImportError as exc:
            raise ConfigError(f"nodes.{self.name}.factory", f"cannot import {module_name!r}: {exc}") from exc
        for part in attr.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError:
                raise ConfigError(
                    f"nodes.{self.name}.factory", f"module {module_name!r} has no attribute {attr!r}"
                ) from None
        if not callable(obj):
            raise ConfigError(f"nodes.{self.name}.factory", f"{self.factory!r} is not callable")
        return obj
