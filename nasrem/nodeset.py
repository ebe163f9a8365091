"""The node set of a run: which processes, their periods, and the wiring their declarations imply.

Each node declares what it reads (with its lockstep lag), writes and waits for
(:meth:`nasrem.runtime.node.Node.declare`); this module adds periods, phases and process options and
derives the rest: the layout's one writer per record (:func:`layout_writers`), each schedule's lockstep
inputs and real-time wake-ups. The servo chain follows the control law::

    joint-space law on a joint plan (the PUMA demo):
      arm ──hw.sensors──▶ sp ──sp.joint_state──▶ executor ──td.command──▶ arm (k+1)
                                                          └──▶ kinematics (x for the history)
    Cartesian law or plan:
      arm ──▶ sp ──▶ kinematics ──wm.kinematics──▶ executor ──▶ arm (k+1)

Slower nodes run half a servo period after the tick: ``dynamics`` and ``avoidance`` every
``wm.dynamics.period_s`` (the executor takes their terms one tick after the state they came from),
``coordinator`` every ``wm.coordinator.period_s``, ``operator``, ``prim`` and ``l2`` (the Level-2
command interface, :mod:`nasrem.l2`) at their rates.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import replace
from typing import Any

from nasrem.config.nodes import node_config
from nasrem.config.sections import RunSections, run_sections
from nasrem.errors import ConfigError
from nasrem.gds.layout import Layout, RecordSpec
from nasrem.initial import with_start_configuration
from nasrem.interfaces.records import build_layout, external_writers
from nasrem.runtime.node import Node
from nasrem.runtime.ports import Ports, check_watches, record_writers
from nasrem.runtime.rt import RtOptions
from nasrem.runtime.schedule import Schedule
from nasrem.runtime.spec import NodeSpec, RestartPolicy

FACTORIES = {
    "arm": "nasrem.hw.arm_node:ArmNode",
    "sp": "nasrem.sp.sp_node:SensoryProcessingNode",
    "coordinator": "nasrem.wm.nodes.coordinator_node:CoordinatorNode",
    "kinematics": "nasrem.wm.nodes.kinematics_node:KinematicsNode",
    "dynamics": "nasrem.wm.nodes.dynamics_node:DynamicsNode",
    "avoidance": "nasrem.wm.nodes.avoidance_node:AvoidanceNode",
    "executor": "nasrem.td.td_node:ServoTaskDecompositionNode",
    "operator": "nasrem.operator.operator_node:OperatorNode",
    "prim": "nasrem.operator.prim_node:PrimNode",
    "l2": "nasrem.l2.command_node:CommandInterfaceNode",
}


#: Nodes that relay input from outside the node set (clients' commands and sets): a lockstep run is
#: bit-identical given the ticks at which their input lands, as it is for ``nasrem set`` and teleop.
GATEWAYS = ("l2",)

#: The arm's place in a replay (``cfg["replay"]``): the recording's sensor stream instead of the plant.
REPLAY_SOURCE = "nasrem.replay.source_node:ReplaySourceNode"


def factory_of(name: str, cfg: dict[str, Any]) -> str:
    """The node's factory (``module:Class``) under ``cfg``: the replay source stands in for the arm in a
    replay; every other node is the run's own."""
    return REPLAY_SOURCE if name == "arm" and cfg.get("replay") else FACTORIES[name]


def servo_period_ns(cfg: dict[str, Any]) -> int:
    return round(1e9 / cfg["servo"]["rate_hz"])


def ticks_of(period_s: float, servo_ns: int, key: str) -> int:
    """A slower node's period in whole servo ticks (lockstep needs whole ticks)."""
    ticks = round(period_s * 1e9 / servo_ns)
    if ticks < 1:
        raise ConfigError(key, f"{period_s} s is shorter than the servo period {servo_ns / 1e9} s")
    return ticks


def node_class(name: str, cfg: dict[str, Any] | None = None) -> type[Node]:
    """The class of node ``name`` under ``cfg`` (imported on first use; a replay's arm is its source)."""
    module_name, _, attr = (factory_of(name, cfg) if cfg is not None else FACTORIES[name]).partition(":")
    cls: type[Node] = getattr(importlib.import_module(module_name), attr)
    return cls


def configuration_of(name: str, cfg: dict[str, Any], sections: RunSections | None = None) -> Any:
    """Node ``name``'s own configuration under ``cfg`` (its class's ``Config``, from the run's typed
    sections; ``cfg`` with its start configuration resolved)."""
    cls = node_class(name, cfg)
    assert cls.Config is not None, f"node {name!r} declares no configuration type"
    return node_config(cls.Config, sections if sections is not None else run_sections(cfg))


def declared_ports(cfg: dict[str, Any]) -> dict[str, Ports]:
    """What every node of the node set declares under ``cfg`` (also the nodes this run does not start,
    e.g. avoidance without obstacles: their records are in every layout)."""
    cfg = with_start_configuration(cfg)
    sections = run_sections(cfg)
    return {name: node_class(name, cfg).declare(configuration_of(name, cfg, sections)) for name in FACTORIES}


def layout_writers(cfg: dict[str, Any]) -> dict[str, str]:
    """Record -> its one writer, from the nodes' declared outputs and the writers outside the node set."""
    return record_writers(declared_ports(cfg), external_writers(cfg["operator"]["input"]))


def build_node_layout(cfg: dict[str, Any], extra_records: list[RecordSpec] | None = None) -> Layout:
    """The run's layout: every record and ring, each with the writer that declared it."""
    return build_layout(cfg["dof"], layout_writers(cfg), extra_records)


def lockstep_chain_cpus(cfg: dict[str, Any]) -> dict[str, tuple[int]]:
    """``servo.lockstep_pairs``: in lockstep, the CPU of each servo-chain node; empty in real time, when
    off, or with fewer than two CPUs to use.

    The arm and SP share one CPU, kinematics and the executor the other. In lockstep each node waits
    for the one before it, so the chain runs one node at a time and a hand-off between processes on
    one core costs a context switch, not a wake-up of the other core. Measured on the project's
    2-core VM (docs/benchmarks.md, "Lockstep placement"): 3-19 % more lockstep cycles per second than
    letting the scheduler place them. In real time the same pinning lowered the compute per node, but
    no pairing won on the sensor-to-torque p99 or the misses, and the arm's misses rose, so real-time
    runs are left to the scheduler.
    """
    if cfg["clock"] != "lockstep" or not cfg["servo"]["lockstep_pairs"]:
        return {}
    cores = cfg["servo"]["cores"]
    cpus = [int(c) for c in cores] if cores else sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return {}
    first, second = (cpus[0],), (cpus[1],)
    return {"arm": first, "sp": first, "kinematics": second, "executor": second}


def build_node_specs(cfg: dict[str, Any]) -> list[NodeSpec]:
    """The NodeSpecs of the run, in start order (the arm last, so it starts when everyone listens).

    Each node's schedule takes its lockstep inputs and real-time wake-ups from the node's own
    declaration (:meth:`nasrem.runtime.node.Node.declare`); this function adds only the periods,
    phases and process options.
    """
    cfg = with_start_configuration(cfg)
    servo = servo_period_ns(cfg)
    dyn = ticks_of(cfg["wm"]["dynamics"]["period_s"], servo, "wm.dynamics.period_s") * servo
    coord = ticks_of(cfg["wm"]["coordinator"]["period_s"], servo, "wm.coordinator.period_s") * servo
    op_ns = ticks_of(1.0 / cfg["operator"]["rate_hz"], servo, "operator.rate_hz") * servo
    prim_ns = ticks_of(1.0 / cfg["prim"]["rate_hz"], servo, "prim.rate_hz") * servo
    l2_ns = ticks_of(1.0 / cfg["l2"]["rate_hz"], servo, "l2.rate_hz") * servo
    cores = cfg["servo"]["cores"]
    prio = cfg["servo"]["realtime_priority"]
    affinity = tuple(int(c) for c in cores) if cores else None
    rt_servo = RtOptions(cpus=affinity, priority=prio or None)
    rt_slow = RtOptions(cpus=affinity, priority=(prio - 1) if prio > 1 else None)
    pairs = lockstep_chain_cpus(cfg)
    policy = RestartPolicy()
    # The slow nodes run half a servo period after the tick, when the chain is done, so they do not
    # take a core from it (docs/benchmarks.md); in lockstep a sub-tick phase rounds down.
    slow_phase = servo // 2
    grid = {
        "operator": (op_ns, slow_phase),
        "prim": (prim_ns, slow_phase),
        "l2": (l2_ns, slow_phase),
        "coordinator": (coord, slow_phase),
        "dynamics": (dyn, slow_phase),
        "avoidance": (dyn, slow_phase),
        "kinematics": (servo, 0),
        "executor": (servo, 0),
        "sp": (servo, 0),
        "arm": (servo, 0),
    }
    names = ["operator", "prim", "coordinator", "dynamics", "kinematics", "executor", "sp", "arm"]
    if cfg["obstacles"]:
        names.insert(2, "avoidance")
    if not cfg.get("replay"):  # a replay's requests come from its recording (written as process l2)
        names.insert(0, "l2")
    slow = {"l2", "operator", "prim", "coordinator", "dynamics", "avoidance"}
    sections = run_sections(cfg)
    ports = declared_ports(cfg)
    check_watches(ports, record_writers(ports, external_writers(cfg["operator"]["input"])), names, gateways=GATEWAYS)
    specs = []
    for n in names:
        period, phase = grid[n]
        declared = ports[n]
        specs.append(
            NodeSpec(
                name=n,
                factory=factory_of(n, cfg),
                config=configuration_of(n, cfg, sections),
                schedule=Schedule(
                    period, phase, wake_on=declared.wake_on, inputs=declared.inputs, wake_on_any=declared.wake_on_any
                ),
                restart_policy=policy,
                rt=rt_slow if n in slow else replace(rt_servo, cpus=pairs[n]) if n in pairs else rt_servo,
                ports=declared,
            )
        )
    return specs
