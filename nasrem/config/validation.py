"""Validation of a run configuration against the schema and its robot, ``--set`` overrides, and loading a file."""

from __future__ import annotations

import copy
import itertools
import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nasrem.config.combinations import check_node_sections, check_task_space, plan_in_the_start_tool_frame
from nasrem.config.robot_facts import RobotFacts, _check_against_robot, robot_facts
from nasrem.config.schema import SCHEMA, Field, _f
from nasrem.description.environment import parse_environment
from nasrem.errors import ConfigError, ConfigErrors, raise_all
from nasrem.interfaces.vocabulary import CARTESIAN_ALGORITHMS, FORCE_SEGMENT_KEYS
from nasrem.yaml_file import load_yaml, read_yaml

#: The keys of a ``robot:`` mapping (nasrem.description.robot_file), settable with --set robot.KEY=...
ROBOT_MAPPING_KEYS = ("file", "name", "base_link", "tip_link", "tool", "locked", "joints", "sensors")


def _schema_at(key: str) -> Field | dict[str, Any]:
    node: Any = SCHEMA
    head, _, rest = key.partition(".")
    if head == "robot" and rest:
        if rest.split(".")[0] not in ROBOT_MAPPING_KEYS:
            raise ConfigError(key, f"unknown key; allowed under robot: {', '.join(ROBOT_MAPPING_KEYS)}")
        return Field("any")
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            parent = ".".join(parts[:i])  # the section that holds the unknown part
            allowed = sorted(node) if isinstance(node, dict) else []
            if not allowed:
                raise ConfigError(key, f"unknown key: {parent} is a value, not a section")
            where = f"under {parent}" if parent else "at the top level"
            raise ConfigError(key, f"unknown key {part!r}; allowed {where}: {', '.join(allowed)}")
        node = node[part]
    return node


def _check(key: str, field: Field, value: Any) -> Any:
    if value is None:
        if field.nullable or field.default is None:
            return None
        raise ConfigError(key, "must not be empty")
    kind = field.kind
    if kind in ("float", "int"):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, f"expected a number, got {value!r}")
        if kind == "int" and not float(value).is_integer():
            raise ConfigError(key, f"expected a whole number, got {value!r}")
        v = int(value) if kind == "int" else float(value)
        if not math.isfinite(v):
            raise ConfigError(key, f"expected a finite number, got {value!r}")
        if (field.lo is not None and v < field.lo) or (field.hi is not None and v > field.hi):
            raise ConfigError(key, f"{v} is out of range [{field.lo}, {field.hi}]")
        if field.soft_hi is not None and v > field.soft_hi:
            warnings.warn(f"{key} = {v} is above the recommended {field.soft_hi}", stacklevel=2)
        return v
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {value!r}")
        return value
    if kind == "robot":  # a name or path, or a mapping (checked when the robot is loaded)
        if isinstance(value, dict):
            return value
        if not isinstance(value, str) or not value:
            raise ConfigError(key, f"expected a robot name, a path or a mapping with file, got {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ConfigError(key, f"expected a non-empty string, got {value!r}")
        return value
    if kind == "choice":
        if value not in field.choices:
            raise ConfigError(key, f"{value!r} is not one of {', '.join(field.choices)}")
        return value
    if kind == "vector":
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, list | tuple) or not value:
            what = f"a list of {field.size} numbers" if field.size is not None else "a number or a list of numbers"
            raise ConfigError(key, f"expected {what}, got {value!r}")
        out = [_check(f"{key}[{i}]", Field("float"), x) for i, x in enumerate(value)]
        if field.size is not None and len(out) != field.size:
            raise ConfigError(key, f"expected {field.size} values, got {len(out)}")
        return out
    if kind == "vectors":
        if not isinstance(value, list) or not value:
            raise ConfigError(key, f"expected a list of lists of numbers, got {value!r}")
        return [_check(f"{key}[{i}]", Field("vector"), row) for i, row in enumerate(value)]
    if kind == "pose":
        if not isinstance(value, dict) or set(value) - {"xyz", "rpy"}:
            raise ConfigError(key, f"expected {{xyz: [x, y, z], rpy: [r, p, y]}}, got {value!r}")
        return {
            "xyz": _check(f"{key}.xyz", Field("vector", size=3), value.get("xyz", [0.0, 0.0, 0.0])),
            "rpy": _check(f"{key}.rpy", Field("vector", size=3), value.get("rpy", [0.0, 0.0, 0.0])),
        }
    return copy.deepcopy(value)  # "any": checked by a dedicated validator


def _validate_tree(prefix: str, schema: dict[str, Any], data: Any) -> dict[str, Any]:
    """The section validated, defaults filled in; every problem in it reported at once."""
    errors: list[ConfigError] = []
    out = _collect_tree(prefix, schema, data, errors)
    raise_all(errors)
    return out


def _collect_tree(prefix: str, schema: dict[str, Any], data: Any, errors: list[ConfigError]) -> dict[str, Any]:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        errors.append(ConfigError(prefix, f"expected a mapping, got {data!r}"))
        data = {}
    for k in data:
        if k not in schema:
            where = f" under {prefix}" if prefix else ""
            key = f"{prefix}.{k}" if prefix else str(k)
            errors.append(ConfigError(key, f"unknown key; allowed{where}: {', '.join(schema)}"))
    out: dict[str, Any] = {}
    for k, sub in schema.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(sub, dict):
            out[k] = _collect_tree(key, sub, data.get(k), errors)
        else:
            try:
                out[k] = _check(key, sub, data[k] if k in data else copy.deepcopy(sub.default))
            except ConfigError as exc:
                errors.append(exc)
                out[k] = copy.deepcopy(sub.default)
    return out


def validate_force_segment(base: dict[str, Any], segment: Any) -> dict[str, Any]:
    """A Level-2 force segment's ``td.force`` values: the run's ``base`` with the segment's own (only
    FORCE_SEGMENT_KEYS: the safety limits stay the run's), validated as the config's are; ConfigError
    names the first bad key."""
    if not isinstance(segment, dict):
        raise ConfigError("td.force", f"a force segment is a mapping of td.force keys, got {segment!r}")
    safety = set(base) - set(FORCE_SEGMENT_KEYS) - {"after_plan"}
    for key in segment:
        if key not in FORCE_SEGMENT_KEYS:
            why = (
                "the run's safety limit: a segment cannot change it"
                if key in safety
                else "the run's, not a segment's"
                if key in base
                else "unknown key"
            )
            raise ConfigError(f"td.force.{key}", f"{why}; a segment sets {', '.join(FORCE_SEGMENT_KEYS)}")
    merged = _validate_tree("td.force", SCHEMA["td"]["force"], {**base, **segment})
    check_force_values(merged)
    return merged


def validate_section(section: str, data: Any) -> dict[str, Any]:
    """One top-level section of the run config (e.g. ``viewer``), defaults filled in, validated."""
    return _validate_tree(section, SCHEMA[section], data)


def parse_override(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` → (dotted key, YAML-parsed value); the key must exist in the schema."""
    if "=" not in item or not item.split("=", 1)[0].strip():
        raise ConfigError("", f"expected KEY=VALUE, got {item!r}", "--set")
    key, raw = item.split("=", 1)
    key = key.strip()
    _schema_at(key)
    try:
        value = load_yaml(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise ConfigError(key, f"cannot parse value {raw!r}") from None
    return key, value


def apply_override(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    robot = data.get("robot")
    if parts[0] == "robot" and len(parts) > 1 and isinstance(robot, str):
        # --set robot.KEY=... on a robot given by name or file: robot.file or robot.description gives
        # another robot (a mapping of its own); any other key is the same robot's mapping form (a URDF or
        # MJCF file is its file:, a shipped name or robot YAML its description:)
        kind = "file" if Path(robot).suffix.lower() in (".urdf", ".xml", ".mjcf") else "description"
        data["robot"] = {} if parts[1] in ("file", "description") else {kind: robot}
    node = data
    for p in parts[:-1]:
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            nxt = {}
            node[p] = nxt
        node = nxt
    node[parts[-1]] = value


def _validate_obstacles(obstacles: Any) -> list[dict[str, Any]]:
    if not isinstance(obstacles, list):
        raise ConfigError("obstacles", "expected a list of spheres")
    out = []
    for i, ob in enumerate(obstacles):
        key = f"obstacles[{i}]"
        if not isinstance(ob, dict):
            raise ConfigError(key, "expected {center: [x, y, z], radius, eta, rho0}")
        for k in ob:
            if k not in ("center", "radius", "eta", "rho0"):
                raise ConfigError(f"{key}.{k}", "unknown key; allowed: center, radius, eta, rho0")
        out.append(
            {
                "center": _check(f"{key}.center", Field("vector", size=3), ob.get("center")),
                "radius": _check(f"{key}.radius", _f(None, "", 1e-4, 100.0), ob.get("radius")),
                "eta": _check(f"{key}.eta", _f(None, "", 0.0, 1e6), ob.get("eta", 0.05)),
                "rho0": _check(f"{key}.rho0", _f(None, "", 1e-4, 100.0), ob.get("rho0", 0.15)),
            }
        )
    return out


#: The per-joint gains each servo algorithm reads (the others are checked when a law that reads them is
#: chosen: a config written for another arm need not fix the gains of laws it does not run).
GAINS_OF = {
    "pd": ("pd_kp", "pd_kv"),
    "pd_gravity": ("pd_kp", "pd_kv"),
    "feedforward": ("pd_kp", "pd_kv"),
    "resolved_rate": ("pd_kp", "pd_kv"),
    "computed_torque": ("kp", "kv"),
    "operational_space": (),
    "hybrid_force": (),
}


def _expand(key: str, values: list[float], n: int) -> list[float]:
    if len(values) == 1:
        return values * n
    if len(values) != n:
        raise ConfigError(key, f"expected 1 or {n} values, got {len(values)}")
    return values


def validate(
    data: Any,
    source: str | None = None,
    robot_check: Callable[[str], int | RobotFacts] | None = None,
    initial: bool = True,
) -> dict[str, Any]:
    """The validated config with defaults filled in; :class:`ConfigError` names the first bad key.

    ``robot_check(name) -> RobotFacts`` (the default loads the robot's description) lets per-joint
    vectors be checked against the robot before any process starts: their sizes, joint positions
    (waypoints, ``plant.initial_q``, ``td.posture``) against the joint limits, and a servo algorithm
    that reads the dynamics against a robot that has them. A bare joint count checks the sizes only.
    The result carries ``dof`` and ``robot_facts`` (:meth:`RobotFacts.as_dict`). ``initial`` False: a
    run-time change of a running configuration (``nasrem set``), whose keys were checked when it loaded.
    """
    try:
        if not isinstance(data, dict):
            raise ConfigError("", "a run configuration must be a mapping")
        if "robot" not in data:
            raise ConfigError("robot", "missing (required)")
        servo = data.get("servo")
        rate_auto = isinstance(servo, dict) and servo.get("rate_hz") == "auto"
        if isinstance(servo, dict) and rate_auto:
            # checked at the default rate; a real-time run's start-up budget picks the rate
            data = {**data, "servo": {**servo, "rate_hz": SCHEMA["servo"]["rate_hz"].default}}
        cfg = _validate_tree("", SCHEMA, data)
        if rate_auto:
            cfg["servo_rate_auto"] = True
        cfg["obstacles"] = _validate_obstacles(cfg["obstacles"])
        parse_environment(cfg["plant"]["environment"])  # (the plant parses it again; refused here first)
        checked = (robot_check or robot_facts)(cfg["robot"])
        facts = RobotFacts(checked) if isinstance(checked, int) else checked
        dof = facts.dof
        cfg["dof"] = dof
        td = cfg["td"]
        used = GAINS_OF[td["servo_algorithm"]]
        for g in ("kp", "kv", "pd_kp", "pd_kv"):
            values = td["gains"][g]
            if values is None:  # (pd_kp / pd_kv: None = from the inertia)
                continue
            if g in used or len(values) in (1, dof):
                td["gains"][g] = _expand(f"td.gains.{g}", values, dof)
            # else: a law the run does not use; checked if a nasrem set switches to it
        for g in ("kp_cartesian", "kv_cartesian"):
            td["gains"][g] = _expand(f"td.gains.{g}", td["gains"][g], 6)
        td["hold"]["kv"] = _expand("td.hold.kv", td["hold"]["kv"], dof)
        for g, values in [*td["gains"].items(), ("hold.kv", td["hold"]["kv"])]:
            for i, x in enumerate(values if isinstance(values, list) else [values]):
                if x is not None and x < 0:
                    raise ConfigError(
                        f"td.gains.{g}" if g != "hold.kv" else "td.hold.kv", f"gains must be >= 0, got {x} at index {i}"
                    )
        traj = td["trajectory"]
        if traj["generate"] == "sweep":
            sweep_trajectory(cfg, facts)
        if traj["waypoints"] is None:
            raise ConfigError("td.trajectory.waypoints", "missing (required): a list of waypoints")
        width = dof if traj["space"] == "joint" else 6
        for i, wp in enumerate(traj["waypoints"]):
            if len(wp) != width:
                what = f"{dof} joint values" if traj["space"] == "joint" else "6 values (xyz [m] + rpy [rad])"
                raise ConfigError(f"td.trajectory.waypoints[{i}]", f"expected {what}, got {len(wp)}")
        nseg = max(len(traj["waypoints"]) - 1, 1)
        traj["segment_s"] = _expand("td.trajectory.segment_s", traj["segment_s"], nseg)
        for i, s in enumerate(traj["segment_s"]):
            if s <= 0:
                raise ConfigError(f"td.trajectory.segment_s[{i}]", f"must be > 0 [s], got {s}")
        for key in ("initial_q",):
            v = cfg["plant"][key]
            if v is not None and len(v) != dof:
                raise ConfigError(f"plant.{key}", f"expected {dof} values, got {len(v)}")
        if td["posture"] is not None and len(td["posture"]) != dof:
            raise ConfigError("td.posture", f"expected {dof} values, got {len(td['posture'])}")
        cart = td["servo_algorithm"] in CARTESIAN_ALGORITHMS
        if cart and td["C_z"]["kind"] == "joint":
            raise ConfigError(
                "td.C_z.kind", f"servo algorithm {td['servo_algorithm']} needs a Cartesian C_z (world or end_effector)"
            )
        if traj["space"] == "cartesian" and td["C_z"]["kind"] == "end_effector":
            plan_in_the_start_tool_frame(cfg)
        if traj["space"] == "cartesian" and td["C_z"]["kind"] != "world":
            raise ConfigError(
                "td.trajectory.space",
                "Cartesian waypoints are poses in C_z = world (or end_effector: relative to the tool at the start)",
            )
        if cart and traj["space"] != "cartesian":
            raise ConfigError("td.trajectory.space", f"{td['servo_algorithm']} tracks a Cartesian trajectory")
        check_task_space(cfg)
        _check_force(cfg, data, initial)
        check_node_sections(cfg, facts)
        try:
            _check_against_robot(cfg, facts)
        except ConfigError as exc:
            exc.also_keys = ("robot",)  # a key that does not fit the robot: the robot is at fault as much
            raise
        cfg["robot_facts"] = facts.as_dict()
        return cfg
    except ConfigError as exc:
        if source:
            raise exc.with_source(source) from None
        raise


def _refusal(key: str, message: str, *also: str) -> ConfigError:
    """A refusal that names ``key`` and the other keys of the combination at fault."""
    exc = ConfigError(key, message)
    exc.also_keys = also
    return exc


def _check_force(cfg: dict[str, Any], data: dict[str, Any], initial: bool) -> None:
    """The force task of hybrid_force (nasrem.td.force_task; in teleoperation the operator's press force,
    nasrem.td.operator_force): a force law needs a Cartesian C_z and plan (checked with the Cartesian
    laws) and its thresholds must be ordered; force segments under another law are refused."""
    td = cfg["td"]
    force, law = td["force"], td["servo_algorithm"]
    raw = data["td"].get("force") if isinstance(data.get("td"), dict) else None
    # set by the user (a configuration validated before carries the defaults: not a force task of its own)
    given = isinstance(raw, dict) and force != _validate_tree("td.force", SCHEMA["td"]["force"], {})
    if law != "hybrid_force":
        if given and initial:  # (a running hybrid_force run may switch law before its force task begins)
            raise _refusal(
                "td.force",
                f"the force task runs under td.servo_algorithm hybrid_force only, not {law}",
                "td.servo_algorithm",
            )
        return
    check_force_values(force)


def check_force_values(force: dict[str, Any]) -> None:
    """A force task's values (``td.force``, validated) that only make sense together."""
    if not any(force["direction"]):
        raise ConfigError("td.force.direction", "must not be zero: the force-controlled direction in C_z axes")
    if not force["contact_n"] < force["set_point_n"] < force["limit_n"]:
        raise _refusal(
            "td.force.set_point_n",
            f"expected contact_n < set_point_n < limit_n, got {force['contact_n']:g}, {force['set_point_n']:g}, "
            f"{force['limit_n']:g} N",
            "td.force.contact_n",
            "td.force.limit_n",
        )


#: The quintic rest-to-rest segment's peak speed and acceleration per unit of travel, in T and T².
QUINTIC_PEAK_SPEED = 1.875
QUINTIC_PEAK_ACCEL = 5.7735


def sweep_trajectory(cfg: dict[str, Any], facts: RobotFacts) -> None:
    """``td.trajectory.generate: sweep``: joint waypoints from the robot's own limits (schema doc).

    The start is ``plant.initial_q``, else the middle of each joint's limits (0 where it has none);
    each joint goes out by ``sweep_fraction`` of its range (π/2 for an unlimited revolute joint, 0.2 m
    for a prismatic one), back through the start to the other side, and back, all joints together,
    at most 0.05 of the range from a limit; each segment takes the longest time any joint needs to keep
    within ``speed_fraction`` of its speed and acceleration limits (rest-to-rest quintics)."""
    traj = cfg["td"]["trajectory"]
    if traj["space"] != "joint":
        raise ConfigError("td.trajectory.generate", "sweep makes joint waypoints: td.trajectory.space must be joint")
    n = facts.dof
    lo = np.array([x if x is not None else -np.inf for x in (facts.lower or (None,) * n)])
    hi = np.array([x if x is not None else np.inf for x in (facts.upper or (None,) * n)])
    prismatic = np.array(facts.prismatic or (False,) * n)
    finite = np.isfinite(lo) & np.isfinite(hi)
    span = np.where(
        finite, np.where(finite, hi - lo, 0.0), np.where(prismatic, 0.2, np.pi / 2) / traj["sweep_fraction"]
    )
    given = cfg["plant"]["initial_q"]
    middle = (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0)) / 2
    q0 = np.array(given, dtype=float) if given is not None else middle
    amp = traj["sweep_fraction"] * span
    room = np.minimum(hi - q0, q0 - lo) - 0.05 * np.where(finite, span, 0.0)
    amp = np.minimum(amp, np.maximum(room, 0.0))
    points = [q0, q0 + amp, q0 - amp, q0]
    v = np.array(facts.velocity_limits or (1.0,) * n) * traj["speed_fraction"]
    a = np.array(facts.acceleration_limits or (5.0,) * n) * traj["speed_fraction"]
    seg = []
    for p0, p1 in itertools.pairwise(points):
        d = np.abs(p1 - p0)
        t = max(float(np.max(QUINTIC_PEAK_SPEED * d / v)), float(np.max(np.sqrt(QUINTIC_PEAK_ACCEL * d / a))), 0.2)
        seg.append(math.ceil(t * 20) / 20)
    traj["waypoints"] = [[float(x) for x in p] for p in points]
    traj["segment_s"] = seg


def load_config(path: str | Path, overrides: list[str] | None = None) -> dict[str, Any]:
    """Read, override (``KEY=VALUE`` dotted keys) and validate a run configuration file.

    A robot path in the file is relative to the file's folder; one given with ``--set robot=PATH`` is
    relative to the current directory (a path on the command line).

    An error names its true source: ``--set`` when the key at fault (or a section holding it) was
    overridden, else the file (or the robot description file it is about).
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError("", f"{p} is a directory, not a config file" if p.is_dir() else f"no such config file: {p}")
    data = read_yaml(p)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError("", "a run configuration must be a mapping", str(p))
    if isinstance(data.get("robot"), str):
        data["robot"] = robot_relative_to(p.parent, data["robot"])
    elif isinstance(data.get("robot"), dict) and isinstance(data["robot"].get("description"), str):
        data["robot"]["description"] = robot_relative_to(p.parent, data["robot"]["description"])
    elif isinstance(data.get("robot"), dict) and isinstance(data["robot"].get("file"), str):
        data["robot"]["file"] = str(Path(robot_relative_to(p.parent, data["robot"]["file"])).resolve())
    set_keys: list[str] = []
    bad_sets: list[ConfigError] = []  # (an unknown key or a bad KEY=VALUE: reported with the rest)
    for item in overrides or []:
        try:
            key, value = parse_override(item)
        except ConfigError as exc:
            bad_sets.append(exc.with_source("--set"))
            continue
        apply_override(data, key, value)
        set_keys.append(key)

    def source_of(exc: ConfigError) -> str:
        keys = (exc.key, *exc.also_keys)
        return "--set" if any(_is_under(k, set_keys) for k in keys) else str(p)

    try:
        cfg = validate(data)
    except ConfigErrors as exc:
        raise ConfigErrors(bad_sets + exc.attributed(source_of).errors) from None
    except ConfigError as exc:
        raise_all([*bad_sets, exc.with_source(source_of(exc))])
        raise
    raise_all(bad_sets)
    cfg["source"] = str(p)
    cfg["overrides"] = list(overrides or [])  # the --set items as given, for the run summary
    return cfg


def robot_relative_to(folder: Path, robot: str) -> str:
    """``robot`` as written in a file in ``folder``: a path is relative to that folder, a name (a shipped
    robot, no folder part and no description suffix) stays a name."""
    from nasrem.description.robot_description import ROBOT_SUFFIXES

    p = Path(robot).expanduser()
    if p.is_absolute():
        return str(p)
    if p.suffix in ROBOT_SUFFIXES or len(p.parts) > 1 or (folder / p).is_file():
        return str(folder / p)
    return robot


def _is_under(key: str, prefixes: list[str]) -> bool:
    """Whether dotted ``key`` is one of ``prefixes``, inside one (``td.gains`` holds ``td.gains.kp[2]``),
    or holds one (an error about ``operator.C_o`` is about a ``--set operator.C_o.T_w``)."""
    return bool(key) and any(
        key == k or key.startswith((f"{k}.", f"{k}[")) or k.startswith((f"{key}.", f"{key}[")) for k in prefixes
    )
