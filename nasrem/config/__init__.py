"""Run configuration: one YAML file per run (``configs/*.yaml``), validated once before any process starts.

Every key is declared in :data:`SCHEMA` with its type, default, allowed values and unit. Validation
rejects unknown keys, wrong types and out-of-range values with a :class:`ConfigError` naming the
dotted key and what is allowed; ``--set KEY=VALUE`` overrides use the same dotted keys and the same
checks. The result is a plain nested dict (JSON-serialisable: the run summary records it) with every
default filled in; :func:`~nasrem.config.sections.run_sections` makes its typed, frozen sections, and
each node receives its own configuration of them (:mod:`nasrem.config.nodes`).

The package: :mod:`~nasrem.config.schema` (every key with its type, default, unit and range),
:mod:`~nasrem.config.robot_facts` (what validation needs of the robot),
:mod:`~nasrem.config.validation` (the checks, overrides, and :func:`load_config`),
:mod:`~nasrem.config.combinations` (keys that only make sense together),
:mod:`~nasrem.config.sections` and :mod:`~nasrem.config.nodes` (the typed sections, each node's own).
"""

from __future__ import annotations

from nasrem.config.robot_facts import RobotFacts, robot_facts
from nasrem.config.schema import CLOCKS, DYNAMICS_TERMS, MODEL_FREE_ALGORITHMS, POSE, SCHEMA, SERVO_ALGORITHMS, Field
from nasrem.config.validation import (
    apply_override,
    load_config,
    parse_override,
    robot_relative_to,
    validate,
    validate_section,
)

__all__ = [
    "CLOCKS",
    "DYNAMICS_TERMS",
    "MODEL_FREE_ALGORITHMS",
    "POSE",
    "SCHEMA",
    "SERVO_ALGORITHMS",
    "Field",
    "RobotFacts",
    "apply_override",
    "load_config",
    "parse_override",
    "robot_facts",
    "robot_relative_to",
    "validate",
    "validate_section",
]
