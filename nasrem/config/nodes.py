"""Each node's own configuration: the typed sections (:mod:`nasrem.config.sections`) it computes from.

A node class names its configuration type (``Node.Config``); the node set builds it from the run's
sections with :func:`node_config` and hands it to the node's ``declare`` and ``configure``. A node sees
nothing of the run beyond its fields. The nodes that serve ``nasrem set`` requests also carry the
validated run document, which only their request inbox reads: a change is revalidated as a whole
(rules across sections are the config's, nasrem.config.validation), then the node takes its new
sections from the result.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, TypeVar

from nasrem.config.sections import (
    GoalsConfig,
    L2Config,
    Obstacle,
    OperatorConfig,
    PlantConfig,
    PrimConfig,
    ReplayConfig,
    RobotSource,
    RunSections,
    ServoConfig,
    SPConfig,
    TDConfig,
    Vector,
    ViewerConfig,
    WMConfig,
)

C = TypeVar("C")


def node_config(cls: type[C], run: RunSections) -> C:
    """Node configuration ``cls`` from the run's sections: each field the run's section of its name."""
    values = {f.name: getattr(run, f.name) for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    if "start_q" in values and values["start_q"] is None:
        raise ValueError(
            f"{cls.__name__}: the start configuration is not resolved (nasrem.initial.with_start_configuration)"
        )
    return cls(**values)


@dataclass(frozen=True)
class ArmNodeConfig:
    """The simulated arm (nasrem.hw.arm_node)."""

    robot: RobotSource
    servo: ServoConfig
    plant: PlantConfig
    start_q: Vector  # [rad | m]


@dataclass(frozen=True)
class SPNodeConfig:
    """Level-1 SP (nasrem.sp.sp_node)."""

    robot: RobotSource
    sp: SPConfig


@dataclass(frozen=True)
class KinematicsNodeConfig:
    """The kinematics support (nasrem.wm.nodes.kinematics_node)."""

    robot: RobotSource
    wm: WMConfig
    td: TDConfig
    start_q: Vector  # [rad | m]


@dataclass(frozen=True)
class DynamicsNodeConfig:
    """The dynamics support and the payload estimate (nasrem.wm.nodes.dynamics_node)."""

    robot: RobotSource
    servo: ServoConfig
    wm: WMConfig
    td: TDConfig
    obstacles: tuple[Obstacle, ...]
    start_q: Vector  # [rad | m]


@dataclass(frozen=True)
class AvoidanceNodeConfig:
    """The avoidance support (nasrem.wm.nodes.avoidance_node)."""

    robot: RobotSource
    wm: WMConfig


@dataclass(frozen=True)
class CoordinatorNodeConfig:
    """The WM coordinator, which also serves ``nasrem set sp.*`` (nasrem.wm.nodes.coordinator_node)."""

    servo: ServoConfig
    sp: SPConfig
    wm: WMConfig
    td: TDConfig
    obstacles: tuple[Obstacle, ...]
    document: dict[str, Any] = field(repr=False)


@dataclass(frozen=True)
class ExecutorNodeConfig:
    """The servo executor with job assignment and planning; serves ``nasrem set td.*`` (nasrem.td.td_node)."""

    robot: RobotSource
    servo: ServoConfig
    plant: PlantConfig
    wm: WMConfig
    td: TDConfig
    operator: OperatorConfig
    goals: GoalsConfig
    obstacles: tuple[Obstacle, ...]
    start_q: Vector  # [rad | m]
    document: dict[str, Any] = field(repr=False)


@dataclass(frozen=True)
class OperatorNodeConfig:
    """The operator interface; serves ``nasrem set operator.*`` (nasrem.operator.operator_node)."""

    robot: RobotSource
    td: TDConfig
    operator: OperatorConfig
    start_q: Vector  # [rad | m]
    document: dict[str, Any] = field(repr=False)


@dataclass(frozen=True)
class PrimNodeConfig:
    """The Level-2 (Prim) stand-in: obstacles; serves ``nasrem set obstacles`` (nasrem.operator.prim_node)."""

    prim: PrimConfig
    obstacles: tuple[Obstacle, ...]
    document: dict[str, Any] = field(repr=False)


@dataclass(frozen=True)
class L2NodeConfig:
    """The Level-2 command interface (nasrem.l2.command_node): commands are checked on the robot, the plant's
    world and the limits before they are accepted."""

    robot: RobotSource
    plant: PlantConfig
    td: TDConfig
    l2: L2Config
    start_q: Vector  # [rad | m]


@dataclass(frozen=True)
class ReplaySourceNodeConfig:
    """The arm replaced by a recording (nasrem.replay.source_node)."""

    replay: ReplayConfig


@dataclass(frozen=True)
class ViewerNodeConfig:
    """The Rerun viewer (nasrem.viewer.viewer_node): an observer of the whole run."""

    run: RunSections
    rerun: dict[str, Any]
    viewer: ViewerConfig
