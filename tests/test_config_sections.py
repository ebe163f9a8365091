"""The typed configuration: sections that mirror the schema, each node given only its own, and the checks
the nodes used to make done by validation before any process starts."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path
from typing import Any

import pytest

from nasrem.config import SCHEMA, Field, load_config
from nasrem.config import nodes as node_configs
from nasrem.config import sections as s
from nasrem.errors import ConfigError
from nasrem.initial import with_start_configuration
from nasrem.nodeset import FACTORIES, build_node_specs, node_class

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

#: Each section dataclass and the schema subtree it mirrors.
SECTIONS: dict[type[Any], tuple[str, ...]] = {
    s.ServoConfig: ("servo",),
    s.OverloadConfig: ("servo", "overload"),
    s.PlantConfig: ("plant",),
    s.SPConfig: ("sp",),
    s.SPRequestConfig: ("sp", "request"),
    s.FilterConfig: ("sp", "filter"),
    s.ComparatorConfig: ("sp", "comparator"),
    s.WristConfig: ("sp", "wrist"),
    s.WMConfig: ("wm",),
    s.KinematicsConfig: ("wm", "kinematics"),
    s.AvoidanceConfig: ("wm", "avoidance"),
    s.PayloadConfig: ("wm", "payload"),
    s.TDConfig: ("td",),
    s.CoordinatesConfig: ("td", "C_z"),
    s.GainsConfig: ("td", "gains"),
    s.ForceConfig: ("td", "force"),
    s.TrajectoryConfig: ("td", "trajectory"),
    s.HoldConfig: ("td", "hold"),
    s.OperatorConfig: ("operator",),
    s.ScriptConfig: ("operator", "script"),
    s.PrimConfig: ("prim",),
    s.L2Config: ("l2",),
    s.GoalsConfig: ("goals",),
    s.ViewerConfig: ("viewer",),
}

#: The kinds of the schema and the field types a section may give them.
KINDS = {
    "float": ("float", "float | None"),
    "int": ("int", "int | None"),
    "bool": ("bool",),
    "choice": ("str",),
    "str": ("str", "str | None"),
    "vector": ("Vector", "Vector | None", "tuple[int, ...] | None"),
    "vectors": ("tuple[Vector, ...]",),
    "pose": ("Pose | None",),
}


def _subtree(path: tuple[str, ...]) -> dict[str, Any]:
    tree: Any = SCHEMA
    for key in path:
        tree = tree[key]
    return tree


@pytest.mark.parametrize("cls", list(SECTIONS), ids=lambda c: c.__name__)
def test_each_section_has_the_schema_keys_and_kinds(cls: type[Any]) -> None:
    tree = _subtree(SECTIONS[cls])
    fields = {f.name: f for f in dataclasses.fields(cls)}
    assert set(fields) == set(tree), f"{cls.__name__} against {'.'.join(SECTIONS[cls])}"
    for name, entry in tree.items():
        declared = str(fields[name].type)
        if isinstance(entry, dict):
            assert declared.endswith("Config"), f"{cls.__name__}.{name}: a subsection, typed {declared}"
        elif isinstance(entry, Field) and entry.kind in KINDS:
            allowed = KINDS[entry.kind]
            nullable = entry.nullable or entry.default is None
            assert declared in allowed and (nullable or "None" not in declared), f"{cls.__name__}.{name}: {declared}"


@pytest.mark.parametrize("config", sorted(p.name for p in CONFIGS.glob("*.yaml")))
def test_every_shipped_config_gives_frozen_typed_sections(config: str) -> None:
    cfg = with_start_configuration(load_config(CONFIGS / config))
    run = s.run_sections(cfg)
    assert run.td.servo_algorithm == cfg["td"]["servo_algorithm"]
    assert run.td.trajectory.waypoints == tuple(
        tuple(float(x) for x in w) for w in cfg["td"]["trajectory"]["waypoints"]
    )
    assert run.start_q is not None and len(run.start_q) == cfg["dof"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        run.td.gains.kp = (1.0,)  # type: ignore[misc]
    assert repr(pickle.loads(pickle.dumps(run))) == repr(run)  # (it crosses into the node processes)


def test_each_node_is_given_its_own_configuration_and_nothing_else() -> None:
    cfg = load_config(CONFIGS / "puma_avoid.yaml")
    specs = {spec.name: spec for spec in build_node_specs(cfg)}
    assert set(specs) <= set(FACTORIES)
    for name, spec in specs.items():
        cls = node_class(name, cfg)
        assert cls.Config is not None and isinstance(spec.config, cls.Config), name
        assert not isinstance(spec.config, dict), name
    assert {f.name for f in dataclasses.fields(node_configs.SPNodeConfig)} == {"robot", "sp"}
    # Only the nodes that serve nasrem set hold the run document (their request inbox revalidates with it).
    with_document = {n for n, spec in specs.items() if hasattr(spec.config, "document")}
    assert with_document == {"coordinator", "executor", "operator", "prim"}


def test_a_node_config_needs_the_resolved_start_configuration() -> None:
    run = s.run_sections(load_config(CONFIGS / "puma.yaml"))
    with pytest.raises(ValueError, match="start configuration"):
        node_configs.node_config(node_configs.ArmNodeConfig, run)


def test_scripted_obstacle_motion_is_checked_and_normalised_before_any_process_starts() -> None:
    motion = '[{"index": 0, "amplitude": [0.1, 0, 0]}]'
    cfg = load_config(CONFIGS / "puma_avoid.yaml", [f"prim.obstacle_motion={motion}"])
    assert cfg["prim"]["obstacle_motion"] == [
        {"index": 0, "amplitude": [0.1, 0.0, 0.0], "period_s": 4.0, "start_s": 0.0}
    ]
    assert s.run_sections(cfg).prim.obstacle_motion == (s.ObstacleMotion(0, (0.1, 0.0, 0.0), 4.0, 0.0),)
    for bad, key in [
        ('[{"index": 5, "amplitude": [0.1, 0, 0]}]', "prim.obstacle_motion[0].index"),
        ('[{"index": 0, "amplitude": [0.1, 0]}]', "prim.obstacle_motion[0].amplitude"),
        ('[{"index": 0, "amplitude": [0.1, 0, 0], "period_s": 0}]', "prim.obstacle_motion[0].period_s"),
        ('[{"index": 0, "amplitude": [0.1, 0, 0], "phase": 1}]', "prim.obstacle_motion[0].phase"),
    ]:
        with pytest.raises(ConfigError) as err:
            load_config(CONFIGS / "puma_avoid.yaml", [f"prim.obstacle_motion={bad}"])
        assert err.value.key == key


def test_the_operators_script_and_the_payload_filter_are_checked_by_validation() -> None:
    with pytest.raises(ConfigError) as err:
        load_config(CONFIGS / "puma_teleop.yaml", ["operator.script.amplitude=[0.01, 0.02]"])
    assert err.value.key == "operator.script.amplitude"
    with pytest.raises(ConfigError) as err:
        load_config(CONFIGS / "puma.yaml", ["wm.payload.estimate=true", "wm.payload.filter_hz=50"])
    assert err.value.key == "wm.payload.filter_hz"


CHAIN = ("arm", "sp", "kinematics", "executor")


@pytest.mark.parametrize(
    ("clock", "overrides", "expected"),
    [
        ("lockstep", {}, ((0,), (0,), (1,), (1,))),  # the first two CPUs the run may use
        ("lockstep", {"cores": [3, 5]}, ((3,), (3,), (5,), (5,))),
        ("lockstep", {"cores": [1]}, ((1,),) * 4),  # one core: nothing to pair
        ("lockstep", {"lockstep_pairs": False}, (None,) * 4),
        ("realtime", {}, (None,) * 4),
        ("realtime", {"cores": [0, 1]}, ((0, 1),) * 4),
    ],
)
def test_lockstep_pins_the_chain_pairwise_and_nothing_else(
    clock: str, overrides: dict[str, Any], expected: tuple[Any, ...], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1, 2})
    cfg = load_config(CONFIGS / "puma.yaml")
    cfg["clock"] = clock
    cfg["servo"].update(overrides)
    specs = {spec.name: spec for spec in build_node_specs(cfg)}
    assert tuple(specs[n].rt.cpus for n in CHAIN) == expected
    # The nodes outside the chain keep the node set's own pinning (servo.cores, or none).
    cores = tuple(overrides["cores"]) if "cores" in overrides else None
    assert {spec.rt.cpus for n, spec in specs.items() if n not in CHAIN} == {cores}
