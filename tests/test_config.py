"""Run configuration: validation names the key and what is allowed; --set overrides; shipped configs."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import pytest

from nasrem.config import (
    DYNAMICS_TERMS,
    MODEL_FREE_ALGORITHMS,
    SCHEMA,
    SERVO_ALGORITHMS,
    apply_override,
    load_config,
    parse_override,
    validate,
)
from nasrem.errors import ConfigError, ConfigErrors, RobotNotFound
from nasrem.requests import revalidate

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "configs").glob("*.yaml"))
CONFIGS = ROOT / "configs"


def minimal(**extra: Any) -> dict[str, Any]:
    """The smallest valid PUMA config (one joint waypoint), plus ``extra`` top-level entries."""
    cfg: dict[str, Any] = {"robot": "puma560", "td": {"trajectory": {"waypoints": [[0.0] * 6]}}}
    cfg.update(extra)
    return cfg


def with_key(key: str, value: Any) -> dict[str, Any]:
    cfg = minimal()
    apply_override(cfg, key, value)
    return cfg


def rejects(cfg: Any, key: str, *fragments: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        validate(cfg)
    err = info.value
    assert err.key == key, str(err)
    assert str(err).startswith(f"{key}: ") if key else True
    for f in fragments:
        assert f in str(err), str(err)
    return err


# ---- the shipped configs -----------------------------------------------------------------------------
def test_the_four_configs_of_the_issue_are_shipped():
    names = {p.name for p in SHIPPED}
    assert {"puma.yaml", "puma_cartesian.yaml", "panda_redundant.yaml", "puma_avoid.yaml"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_configs_validate_without_warnings(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cfg = load_config(path)
    assert cfg["source"] == str(path)
    n = cfg["dof"]
    for g in ("kp", "kv", "pd_kp", "pd_kv"):
        given = cfg["td"]["gains"][g]
        assert given is None or len(given) == n  # per-joint gains expanded (pd: None = from the inertia)
    assert len(cfg["td"]["gains"]["kp_cartesian"]) == 6


def test_defaults_are_filled_in():
    cfg = validate(minimal())
    assert cfg["servo"]["rate_hz"] == 1000.0
    assert cfg["wm"]["dynamics"]["period_s"] == 0.012
    assert cfg["td"]["servo_algorithm"] == "computed_torque"
    assert cfg["td"]["gains"]["kp"] == [400.0] * 6
    assert cfg["td"]["trajectory"]["segment_s"] == [2.0]
    assert cfg["dof"] == 6


# ---- unknown keys, types, ranges ---------------------------------------------------------------------
def test_unknown_top_level_key_lists_the_allowed_ones():
    rejects(minimal(bogus=1), "bogus", "unknown key", "robot", "servo", "td")


def test_unknown_nested_key_names_the_dotted_path():
    rejects(with_key("td.gains.kpp", 1), "td.gains.kpp", "unknown key", "under td.gains", "kp", "kv")


def test_missing_robot_and_waypoints():
    rejects({"td": {"trajectory": {"waypoints": [[0.0] * 6]}}}, "robot", "missing")
    rejects({"robot": "puma560"}, "td.trajectory.waypoints", "missing")


def test_unknown_robot_lists_the_shipped_ones():
    err = rejects(minimal(robot="r2d2"), "robot", "unknown robot", "puma560", "panda")
    assert isinstance(err, RobotNotFound)


@pytest.mark.parametrize(
    ("key", "value", "fragment"),
    [
        ("servo.rate_hz", "fast", "expected a number"),
        ("servo.rate_hz", True, "expected a number"),  # a bool is not a number
        ("plant.seed", 1.5, "expected a whole number"),
        ("plant.friction_scale", float("nan"), "expected a finite number"),
        ("td.servo_algorithm", "magic", "one of pd, pd_gravity, computed_torque"),
        ("sp.filter.kind", 3, "one of kalman, none"),
        ("td.gains.kp", "high", "expected a number or a list of numbers"),
        ("td.C_z.T_w", {"xyz": [0, 0, 0], "rot": [0, 0, 0]}, "expected {xyz"),
        ("td", 5, "expected a mapping"),
    ],
)
def test_wrong_types_are_rejected_naming_the_key(key, value, fragment):
    rejects(with_key(key, value), key, fragment)


def test_wrong_type_inside_a_list_names_the_element():
    rejects(with_key("td.gains.kv", [40, "x", 40]), "td.gains.kv[1]", "expected a number")


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("servo.rate_hz", 10.0),
        ("servo.rate_hz", 1e5),
        ("wm.dynamics.period_s", 0.0),
        ("plant.payload_mass_kg", -1.0),
        ("sp.comparator.fault_after_cycles", 0),
        ("td.gains.k_posture", -5.0),
    ],
)
def test_out_of_range_values_state_the_range(key, value):
    rejects(with_key(key, value), key, "out of range [")


def test_above_the_recommended_dynamics_period_is_a_warning_not_an_error():
    with pytest.warns(UserWarning, match=r"wm.dynamics.period_s = 0.02 is above the recommended 0.016"):
        cfg = validate(with_key("wm.dynamics.period_s", 0.02))
    assert cfg["wm"]["dynamics"]["period_s"] == 0.02


# ---- per-joint and per-waypoint sizes ---------------------------------------------------------------
@pytest.mark.parametrize("key", ["td.gains.kp", "td.gains.kv", "td.gains.pd_kp", "td.gains.pd_kv", "td.hold.kv"])
def test_per_joint_gains_take_one_or_n_values(key):
    cfg = validate(with_key(key, [1, 2, 3, 4, 5, 6]))
    node = cfg
    for part in key.split("."):
        node = node[part]
    assert node == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    bad = with_key(key, [1, 2, 3])
    if key.startswith("td.gains.pd_"):
        bad["td"]["servo_algorithm"] = "pd"  # checked by length for a law that reads them
    rejects(bad, key, "expected 1 or 6 values, got 3")


def test_cartesian_gains_take_one_or_six_values():
    assert validate(with_key("td.gains.kp_cartesian", 100))["td"]["gains"]["kp_cartesian"] == [100.0] * 6
    rejects(with_key("td.gains.kv_cartesian", [1, 2]), "td.gains.kv_cartesian", "expected 1 or 6 values")


def test_vector_sizes_against_the_robot():
    rejects(with_key("plant.initial_q", [0.0] * 7), "plant.initial_q", "expected 6 values, got 7")
    rejects(with_key("td.posture", [0.0] * 5), "td.posture", "expected 6 values, got 5")
    rejects(with_key("plant.payload_com_m", [0.0, 0.0]), "plant.payload_com_m", "expected 3 values, got 2")
    cfg = minimal()
    cfg["td"]["trajectory"]["waypoints"] = [[0.0] * 6, [0.0] * 5]
    rejects(cfg, "td.trajectory.waypoints[1]", "expected 6 joint values, got 5")


def test_segment_durations_match_the_waypoints():
    cfg = minimal()
    cfg["td"]["trajectory"].update(waypoints=[[0.0] * 6] * 3, segment_s=[1.0, 2.0, 3.0])
    rejects(cfg, "td.trajectory.segment_s", "expected 1 or 2 values, got 3")
    cfg["td"]["trajectory"]["segment_s"] = [1.0, -2.0]
    rejects(cfg, "td.trajectory.segment_s[1]", "must be > 0 [s]")


def test_cartesian_waypoints_are_six_values_in_world():
    cfg = minimal()
    cfg["td"].update(servo_algorithm="operational_space", C_z={"kind": "world"})
    cfg["td"]["trajectory"].update(space="cartesian", waypoints=[[0.4, 0, 0.5, 3.14, 0, 0], [0.4, 0, 0.5]])
    rejects(cfg, "td.trajectory.waypoints[1]", "6 values (xyz [m] + rpy [rad])")


def test_cartesian_algorithms_need_a_cartesian_c_z_and_path():
    rejects(with_key("td.servo_algorithm", "operational_space"), "td.C_z.kind", "needs a Cartesian C_z")
    cfg = with_key("td.servo_algorithm", "resolved_rate")
    cfg["td"]["C_z"] = {"kind": "world"}
    rejects(cfg, "td.trajectory.space", "tracks a Cartesian trajectory")


def test_obstacles_are_checked_entry_by_entry():
    bad_key = minimal(obstacles=[{"center": [0, 0, 1], "radius": 0.1, "colour": "red"}])
    rejects(bad_key, "obstacles[0].colour", "unknown key", "center, radius, eta, rho0")
    rejects(minimal(obstacles=[{"center": [0, 0], "radius": 0.1}]), "obstacles[0].center", "expected 3 values")
    rejects(minimal(obstacles=[{"center": [0, 0, 1], "radius": -0.1}]), "obstacles[0].radius", "out of range")
    ok = validate(minimal(obstacles=[{"center": [0, 0, 1], "radius": 0.1}]))
    assert ok["obstacles"][0]["eta"] > 0 and ok["obstacles"][0]["rho0"] > 0  # defaults


# ---- --set overrides and files -------------------------------------------------------------------------
def test_parse_override_reads_yaml_values_and_checks_the_key():
    assert parse_override("wm.dynamics.period_s=0.016") == ("wm.dynamics.period_s", 0.016)
    assert parse_override("td.gains.kp=[1, 2, 3, 4, 5, 6]") == ("td.gains.kp", [1, 2, 3, 4, 5, 6])
    assert parse_override("td.servo_algorithm=pd") == ("td.servo_algorithm", "pd")
    with pytest.raises(ConfigError, match=r"^--set: expected KEY=VALUE, got 'td.servo_algorithm'"):
        parse_override("td.servo_algorithm")
    with pytest.raises(ConfigError) as info:
        parse_override("wm.dynamics.periods=0.016")
    assert info.value.key == "wm.dynamics.periods"
    assert "allowed under wm.dynamics: period_s" in str(info.value)


def test_set_overrides_apply_with_dotted_keys(tmp_path):
    path = ROOT / "configs" / "puma.yaml"
    cfg = load_config(path, ["wm.dynamics.period_s=0.016", "td.servo_algorithm=pd", "plant.payload_mass_kg=1.5"])
    assert cfg["wm"]["dynamics"]["period_s"] == 0.016
    assert cfg["td"]["servo_algorithm"] == "pd"
    assert cfg["plant"]["payload_mass_kg"] == 1.5
    assert cfg["td"]["trajectory"]["waypoints"] == load_config(path)["td"]["trajectory"]["waypoints"]
    # A section the file does not have is created.
    p = tmp_path / "c.yaml"
    p.write_text("robot: puma560\ntd:\n  trajectory:\n    waypoints: [[0, 0, 0, 0, 0, 0]]\n")
    assert load_config(p, ["sp.comparator.max_jump_rad=0.1"])["sp"]["comparator"]["max_jump_rad"] == 0.1


def test_set_overrides_are_validated_like_the_file():
    path = ROOT / "configs" / "puma.yaml"
    with pytest.raises(ConfigError) as info:
        load_config(path, ["servo.rate_hz=5"])
    assert info.value.key == "servo.rate_hz"
    assert str(info.value).startswith("--set: servo.rate_hz: 5.0 is out of range")  # not the file
    with pytest.raises(ConfigError, match="is not one of pd, pd_gravity"):
        load_config(path, ["td.servo_algorithm=fast"])


def test_file_errors_are_one_line_naming_the_file(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: puma560\ntd: [unclosed\n")
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    assert "YAML syntax error at line" in str(info.value) and "\n" not in str(info.value)
    listy = tmp_path / "list.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_config(listy)


def test_every_schema_leaf_is_documented():
    def leaves(node: dict[str, Any], prefix: str = ""):
        for k, v in node.items():
            if isinstance(v, dict):
                yield from leaves(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v

    for key, field in leaves(SCHEMA):
        assert field.doc, f"{key} has no doc string"


# ---- numbers are numbers in every file and --set (YAML 1.2 floats) -------------------------------------
@pytest.mark.parametrize(
    ("text", "number"),
    [("1e-3", 0.001), ("12e-3", 0.012), ("1E3", 1000.0), (".5e-2", 0.005), ("1.5e3", 1500.0), ("-2e+1", -20.0)],
)
def test_scientific_notation_is_a_number_in_overrides(text, number):
    _, value = parse_override(f"wm.dynamics.period_s={text}")
    assert value == number and isinstance(value, float)


def test_scientific_notation_is_a_number_in_config_files_and_set(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(
        "robot: puma560\nwm:\n  dynamics: {period_s: 12e-3}\ntd:\n  trajectory:\n    waypoints: [[0, 0, 0, 0, 0, 0]]\n"
    )
    cfg = load_config(p, ["servo.rate_hz=1e3", "wm.kinematics.w0=1e-3"])
    assert cfg["wm"]["dynamics"]["period_s"] == 0.012
    assert cfg["servo"]["rate_hz"] == 1000.0
    assert cfg["wm"]["kinematics"]["w0"] == 0.001


def test_what_is_not_a_number_stays_what_it_was():
    assert parse_override("plant.seed=12") == ("plant.seed", 12)  # an int stays an int
    for text in ("e3", "1e", "1e-", "puma560", "1_e3"):
        assert parse_override(f"robot={text}") == ("robot", text)


# ---- every error names its true source: the file, or --set ---------------------------------------------
def test_errors_name_the_file_or_set_whichever_holds_the_value(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("robot: puma560\nservo: {rate_hz: 5}\ntd:\n  trajectory:\n    waypoints: [[0, 0, 0, 0, 0, 0]]\n")
    with pytest.raises(ConfigError, match=rf"^{p}: servo.rate_hz: 5.0 is out of range"):
        load_config(p)
    with pytest.raises(ConfigError, match=r"^--set: servo.rate_hz: 1.0 is out of range"):
        load_config(p, ["servo.rate_hz=1"])
    with pytest.raises(ConfigError, match=r"^--set: td.gains.kp\[1\]: expected a number"):
        load_config(p, ["servo.rate_hz=1e3", "td.gains={kp: [1, x]}"])  # a section set whole
    with pytest.raises(ConfigError, match=r"^--set: wm.dynamics.periods: unknown key"):
        load_config(p, ["wm.dynamics.periods=0.01", "servo.rate_hz=1e3"])
    with pytest.raises(ConfigErrors) as several:  # an unknown --set key and the file's own problem, at once
        load_config(p, ["wm.dynamics.periods=0.01"])
    assert [e.source for e in several.value.errors] == ["--set", str(p)]
    with pytest.raises(RobotNotFound, match=r"^--set: robot: unknown robot 'r2d2'"):
        load_config(p, ["servo.rate_hz=1e3", "robot=r2d2"])


# ---- a path written in a file is relative to that file; one on the command line to the current directory
ONE_LINK_ROBOT = (
    "name: one\nconvention: standard\n"
    "links:\n  - {joint: revolute, a: 0.4, alpha: 0, d: 0, theta: 0, limits: [-3, 3], mass: 1.0, com: [-0.2, 0, 0],"
    " inertia: [0.001, 0.02, 0.02, 0, 0, 0], motor: {torque_limit: 50}}\n"
)
ONE_LINK_CONFIG = "td:\n  gains: {pd_kp: 40, pd_kv: 4}\n  trajectory:\n    waypoints: [[0.0], [0.3]]\n"


def test_a_robot_path_in_a_config_file_is_relative_to_the_file(tmp_path, monkeypatch):
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "one.yaml").write_text(ONE_LINK_ROBOT)
    (tmp_path / "configs").mkdir()
    cfg_path = tmp_path / "configs" / "one.yaml"
    cfg_path.write_text("robot: ../robots/one.yaml\n" + ONE_LINK_CONFIG)
    elsewhere = tmp_path / "a" / "b"
    elsewhere.mkdir(parents=True)
    monkeypatch.chdir(elsewhere)  # ../robots/one.yaml from here does not exist
    cfg = load_config(cfg_path)
    assert cfg["dof"] == 1
    assert Path(cfg["robot"]).resolve() == (tmp_path / "robots" / "one.yaml").resolve()
    # A name stays a name: a shipped robot, wherever the config is.
    stanford = ["robot=stanford", "td.servo_algorithm=pd", "td.trajectory.waypoints=[[0, 0, 0.5, 0, 0, 0]]"]
    assert load_config(cfg_path, stanford)["dof"] == 6


def test_a_robot_path_given_with_set_is_relative_to_the_current_directory(tmp_path, monkeypatch):
    (tmp_path / "one.yaml").write_text(ONE_LINK_ROBOT)
    (tmp_path / "configs").mkdir()
    cfg_path = tmp_path / "configs" / "c.yaml"
    cfg_path.write_text("robot: puma560\n" + ONE_LINK_CONFIG)
    monkeypatch.chdir(tmp_path)
    assert load_config(cfg_path, ["robot=one.yaml"])["dof"] == 1
    with pytest.raises(ConfigError, match=r"^--set: robot: no such robot description file: missing.yaml"):
        load_config(cfg_path, ["robot=missing.yaml"])


def test_a_missing_robot_file_names_the_config_and_where_it_looked(tmp_path):
    cfg_path = tmp_path / "c.yaml"
    cfg_path.write_text("robot: robots/none.yaml\n" + ONE_LINK_CONFIG)
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path)
    assert str(info.value) == f"{cfg_path}: robot: no such robot description file: {tmp_path / 'robots' / 'none.yaml'}"


# ---- checked against the robot before any process starts: joint limits, dynamics ----------------------
PUMA_Q = [0.0, -0.5, 0.5, 0.0, 0.8, 0.0]
STANFORD_Q = [0.0, 0.0, 0.5, 0.0, 0.0, 0.0]  # joint 3 is prismatic, [0.3048, 1.27] m


def test_every_servo_algorithm_is_model_free_or_says_what_it_reads():
    assert sorted(MODEL_FREE_ALGORITHMS + tuple(DYNAMICS_TERMS)) == sorted(SERVO_ALGORITHMS)


@pytest.mark.parametrize("algorithm", ["computed_torque", "pd_gravity", "feedforward"])
def test_a_law_that_reads_the_dynamics_is_refused_on_a_robot_without_them(algorithm):
    cfg = {"robot": "stanford", "td": {"servo_algorithm": algorithm, "trajectory": {"waypoints": [STANFORD_Q]}}}
    rejects(cfg, "td.servo_algorithm", f"{algorithm} reads", "robot stanford has none", "no mass on links 1, 2", "pd")
    cfg["td"]["servo_algorithm"] = "pd"  # model-free: fine
    assert validate(cfg)["robot_facts"]["has_dynamics"] is False


def test_cartesian_laws_are_refused_on_a_robot_without_dynamics_too():
    td = {"C_z": {"kind": "world"}, "trajectory": {"space": "cartesian", "waypoints": [[0.5, 0, 0.5, 0, 0, 0]]}}
    for algorithm in ("operational_space", "resolved_rate"):
        cfg = {"robot": "stanford", "td": {**td, "servo_algorithm": algorithm}}
        rejects(cfg, "td.servo_algorithm", f"{algorithm} reads", "has none")


def test_the_payload_estimate_is_refused_on_a_robot_without_dynamics():
    cfg = {"robot": "stanford", "wm": {"payload": {"estimate": True}}}
    cfg["td"] = {"servo_algorithm": "pd", "trajectory": {"waypoints": [STANFORD_Q]}}
    rejects(cfg, "wm.payload.estimate", "needs the arm's dynamics", "robot stanford has none")


def test_run_of_the_demo_on_a_robot_without_dynamics_exits_2_naming_the_key(capsys):
    from nasrem.cli import main

    puma = str(ROOT / "configs" / "puma.yaml")
    assert main(["run", puma, "--set", "robot=stanford", "--lockstep", "--duration", "2", "--rerun", "off"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    # the robot came from --set: that is the source named (the file's computed_torque is no error on the PUMA)
    assert err[0].startswith("nasrem: error: --set: td.servo_algorithm: computed_torque reads A, C and g"), err
    assert "robot stanford has none" in err[0]


def test_waypoints_outside_the_joint_limits_are_refused_naming_the_joint_and_limit():
    cfg = minimal()
    cfg["td"]["trajectory"]["waypoints"] = [PUMA_Q, [3.5, 0.0, 0.0, 0.0, 0.0, 0.0]]
    rejects(cfg, "td.trajectory.waypoints[1]", "joint 1 at 3.5 rad", "limits [-2.79253, 2.79253] rad", "puma560")
    cfg["td"]["trajectory"]["waypoints"] = [PUMA_Q, [2.79253, 0.0, 0.0, 0.0, 0.0, 0.0]]  # at the limit: fine
    validate(cfg)
    stanford = {"robot": "stanford", "td": {"servo_algorithm": "pd", "trajectory": {"waypoints": [[0.0] * 6]}}}
    rejects(stanford, "td.trajectory.waypoints[0]", "joint 3 at 0 m", "limits [0.3048, 1.27] m")


def test_initial_q_and_posture_outside_the_joint_limits_are_refused():
    rejects(with_key("plant.initial_q", [0.0, 0.0, 0.0, 0.0, 0.0, 5.0]), "plant.initial_q", "joint 6 at 5 rad")
    rejects(with_key("td.posture", [0.0, -1.0, 0.0, 0.0, 0.0, 0.0]), "td.posture", "joint 2 at -1 rad")


def test_an_out_of_limit_waypoint_from_set_names_set(tmp_path):
    with pytest.raises(ConfigError, match=r"^--set: td.trajectory.waypoints\[0\]: joint 1 at 3.5 rad is outside"):
        load_config(ROOT / "configs" / "puma.yaml", ["td.trajectory.waypoints=[[3.5, 0, 0, 0, 0, 0]]"])


def test_run_time_changes_are_checked_against_the_robot_too():
    cfg = validate({"robot": "stanford", "td": {"servo_algorithm": "pd", "trajectory": {"waypoints": [STANFORD_Q]}}})
    with pytest.raises(ConfigError, match=r"td.servo_algorithm: computed_torque reads A, C and g"):
        revalidate(cfg, "td.servo_algorithm", "computed_torque")
    with pytest.raises(ConfigError, match=r"td.posture: joint 3 at 2 m is outside its limits"):
        revalidate(cfg, "td.posture", [0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    assert revalidate(cfg, "td.gains.pd_kp", 100)["td"]["gains"]["pd_kp"] == [100.0] * 6


def test_a_key_that_does_not_fit_a_robot_set_on_the_command_line_blames_the_command_line() -> None:
    """``--set robot=stanford`` on the PUMA demo: computed torque needs dynamics Stanford lacks; the key at
    fault is td.servo_algorithm, but the value that made it wrong came from --set."""
    with pytest.raises(ConfigError) as err:
        load_config(ROOT / "configs" / "puma.yaml", ["robot=stanford"])
    assert str(err.value).startswith("--set: td.servo_algorithm: computed_torque reads"), str(err.value)


# ---- the task-space contract: what job assignment cannot map is refused ---------------------------------
@pytest.mark.parametrize(
    ("config", "overrides", "key"),
    [
        # (the issue's reproductions, a world C_o on a joint plan and a joint C_o on a Cartesian one, are
        # mapped now: tests/test_space_mapping.py) a Cartesian C_o on a joint plan that is not world ...
        ("puma.yaml", ["operator.algorithm=teleoperation", "operator.C_o.kind=end_effector"], "operator.C_o.kind"),
        # ... a joint C_o under hybrid_force, whose f_0 is along C_z's axes ...
        ("puma_force.yaml", ["operator.algorithm=teleoperation", "operator.C_o.kind=joint"], "operator.C_o.kind"),
        # ... a C_o of another kind than C_z's (a world C_o with other frames is mapped: test_operator_mapping) ...
        ("puma_teleop.yaml", ["operator.C_o.kind=end_effector"], "operator.C_o"),
        # ... and a joint-space law on a Cartesian plan (θ_d left at the start)
        ("puma_cartesian.yaml", ["td.servo_algorithm=computed_torque"], "td.servo_algorithm"),
    ],
)
def test_a_combination_job_assignment_cannot_map_is_refused_naming_its_keys(
    config: str, overrides: list[str], key: str
) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(CONFIGS / config, overrides)
    assert exc.value.key == key and exc.value.source == "--set"


def test_autonomous_operation_takes_any_c_o() -> None:
    """In autonomous operation the operator's set point is not used: its C_o is not checked."""
    load_config(CONFIGS / "puma.yaml", ["operator.C_o.kind=end_effector"])


def test_gains_of_a_law_the_run_does_not_use_are_not_demanded_by_length() -> None:
    """A 6-joint config's pd gains on the 7-joint Panda under computed torque: accepted (the pd gains
    are not used); switching to pd at run time is then refused, naming them."""
    cfg = load_config(CONFIGS / "puma.yaml", ["robot=panda", "td.trajectory.generate=sweep", "plant.initial_q=null"])
    assert len(cfg["td"]["gains"]["pd_kp"]) == 6 and cfg["dof"] == 7
    with pytest.raises(ConfigError) as exc:
        revalidate(cfg, "td.servo_algorithm", "pd")
    assert exc.value.key == "td.gains.pd_kp"


def test_every_problem_of_a_file_is_reported_at_once_each_with_its_source(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(
        "robot: puma560\nservo: {rate_hz: fast, colour: red}\n"
        "td:\n  trajectory: {waypoints: [[0, 0, 0, 0, 0, 0], [0.1, 0, 0, 0, 0, 0]], dwell_s: 120}\n"
    )
    with pytest.raises(ConfigErrors) as exc:
        load_config(path, ["wm.dynamics.period_s=-1"])
    got = {(e.key, e.source) for e in exc.value.errors}
    assert got == {
        ("servo.colour", str(path)),
        ("servo.rate_hz", str(path)),
        ("td.trajectory.dwell_s", str(path)),
        ("wm.dynamics.period_s", "--set"),
    }
    assert str(exc.value).startswith("4 problems:") and exc.value.exit_code == 2


def test_every_problem_of_a_robot_file_is_reported_at_once(tmp_path: Path) -> None:
    from nasrem.description.robot_description import RobotDescription

    path = tmp_path / "arm.yaml"
    path.write_text(
        "name: arm\nconvention: standard\nlinks:\n"
        "  - {joint: revolute, a: 0.3, alpha: 0, d: 0, theta: 0, mass: -1}\n"
        "  - {joint: twisty, a: 0.3, alpha: 0, d: 0, theta: 0}\n"
        "  - {joint: revolute, a: 0.3, alpha: 0, d: 0, theta: 0, limits: [1, -1]}\n"
    )
    with pytest.raises(ConfigErrors) as exc:
        RobotDescription.load(path)
    assert [e.key for e in exc.value.errors] == ["links[0].mass", "links[1].joint", "links[2].limits"]
    assert all(e.source == str(path) for e in exc.value.errors)
