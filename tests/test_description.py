"""Robot descriptions: validation errors name the key, shipped robots load, the CLI exports them."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

import nasrem
from nasrem.cli import main
from nasrem.description import RobotDescription, available_robots
from nasrem.description.mjcf import physical_inertia
from nasrem.errors import ConfigError, RobotNotFound

PUMA_YAML = Path(__file__).resolve().parents[1] / "robots" / "puma560" / "puma560.yaml"


def puma_dict() -> dict:
    return yaml.safe_load(PUMA_YAML.read_text())


def test_shipped_robots_are_listed_and_load() -> None:
    assert available_robots() == ["panda", "puma560", "puma560_wl", "stanford"]
    dofs = {name: nasrem.load_robot(name).dof for name in available_robots()}
    assert dofs == {"panda": 7, "puma560": 6, "puma560_wl": 6, "stanford": 6}
    assert nasrem.load_robot("stanford").description.is_prismatic().tolist() == [0, 0, 1, 0, 0, 0]


def test_puma_actuators_are_reflected_to_the_joints() -> None:
    desc = RobotDescription.load("puma560")
    np.testing.assert_allclose(desc.armature()[0], 0.0002 * 62.6111**2)
    np.testing.assert_allclose(desc.viscous_friction()[1], 0.000817 * 107.815**2)
    pos, neg = desc.coulomb_friction()
    np.testing.assert_allclose([pos[2], neg[2]], [0.132 * 53.7063, -0.105 * 53.7063])
    robot = nasrem.load_robot("puma560")
    np.testing.assert_allclose(robot.model.armature, desc.armature())
    f = robot.friction(np.array([1.0, -1.0, 0.0, 0.5, 0.0, 0.0]))
    assert f[0] < 0 and f[1] > 0 and f[2] == 0.0 and f[4] == 0.0  # opposes motion, zero at rest


@pytest.mark.parametrize(
    ("mutate", "key", "fragment"),
    [
        (lambda d: d.update(colour="red"), "colour", "unknown key"),
        (lambda d: d.update(convention="craig"), "convention", "standard, modified, whitney_lozinski"),
        (lambda d: d["links"][1].update(mass="heavy"), "links[1].mass", "expected a number"),
        (lambda d: d["links"][2].update(mass=-1.0), "links[2].mass", ">= 0"),
        (lambda d: d["links"][0].update(joint="spherical"), "links[0].joint", "revolute, prismatic"),
        (lambda d: d["links"][0].update(limits=[1.0, -1.0]), "links[0].limits", "below"),
        (lambda d: d["links"][3].pop("alpha"), "links[3].alpha", "missing"),
        (lambda d: d["links"][1].update(inertia=[1, 2]), "links[1].inertia", "list of 6"),
        (lambda d: d["links"][1].update(inertia=[-1, 0.5, 0.5, 0, 0, 0]), "links[1].inertia", "positive"),
        (lambda d: d["links"][1]["motor"].update(gear_ratio=0), "links[1].motor.gear_ratio", "not be 0"),
        (lambda d: d["links"][1]["motor"].update(coulomb=[-0.1, 0.1]), "links[1].motor.coulomb", "T_c+"),
        (lambda d: d["links"][1]["motor"].update(torque_limit=0), "links[1].motor.torque_limit", "> 0"),
        (lambda d: d.update(base={"xyz": [0, 0]}), "base.xyz", "list of 3"),
        (lambda d: d.update(links=[]), "links", "non-empty"),
    ],
)
def test_bad_descriptions_name_the_key(mutate, key: str, fragment: str) -> None:
    data = copy.deepcopy(puma_dict())
    mutate(data)
    with pytest.raises(ConfigError) as err:
        RobotDescription.from_dict(data, source="test.yaml")
    assert err.value.key == key
    assert fragment in str(err.value)
    assert str(err.value).startswith("test.yaml: ")


def test_yaml_syntax_error_names_the_line(tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nlinks: [\n  - {a: 1\n")
    with pytest.raises(ConfigError, match="YAML syntax error at line"):
        RobotDescription.load(bad)


def test_unknown_robot_lists_the_shipped_ones() -> None:
    with pytest.raises(RobotNotFound, match="panda, puma560, puma560_wl, stanford"):
        nasrem.load_robot("r2d2")


def test_physical_inertia_fixes_only_what_violates_the_triangle_inequality() -> None:
    ok = np.diag([0.1, 0.2, 0.25])
    same, changed = physical_inertia(ok)
    assert not changed and same is ok
    puma3 = np.diag([0.066, 0.086, 0.0125])
    fixed, changed = physical_inertia(puma3)
    w = np.linalg.eigvalsh(fixed)
    assert changed and w[0] + w[1] >= w[2]
    assert np.isclose(fixed[1, 1], 0.086)  # the largest moment is kept


def test_cli_exports_mjcf_and_urdf(tmp_path, capsys) -> None:
    mjcf, urdf = tmp_path / "p.xml", tmp_path / "p.urdf"
    assert main(["robot", "export", "puma560", "--mjcf", str(mjcf), "--urdf", str(urdf)]) == 0
    model = mujoco.MjModel.from_xml_path(str(mjcf))
    assert model.nu == 6 and model.nsensor == 6 * 3 + 2
    assert nasrem.load_robot(str(urdf)).dof == 6
    assert "wrote" in capsys.readouterr().out


def test_cli_reports_user_mistakes_in_one_line_without_traceback() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "nasrem.cli", "robot", "export", "r2d2"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "unknown robot 'r2d2'" in proc.stderr and "Traceback" not in proc.stderr


def test_robot_files_read_scientific_notation_as_numbers(tmp_path: Path) -> None:
    """The same YAML 1.2 floats as run configs: 2E-4 (no dot) and 1.5e3 (no exponent sign)."""
    path = tmp_path / "one.yaml"
    path.write_text(
        "name: one\nconvention: standard\nlinks:\n"
        "  - {joint: revolute, a: 0.3, alpha: 0, d: 0, theta: 0, mass: 1.5e0,\n"
        "     motor: {inertia: 2E-4, gear_ratio: 1.5e1, torque_limit: 1e2}}\n"
    )
    lk = RobotDescription.load(path).links[0]
    assert (lk.mass, lk.motor.inertia, lk.motor.gear_ratio, lk.motor.torque_limit) == (1.5, 2e-4, 15.0, 100.0)


def test_the_convention_is_required_not_silently_standard() -> None:
    """Standard and modified DH give different arms from the same rows: a missing convention is an error."""
    data = puma_dict()
    del data["convention"]
    with pytest.raises(ConfigError) as err:
        RobotDescription.from_dict(data, source="test.yaml")
    assert err.value.key == "convention"
    assert str(err.value) == "test.yaml: convention: missing (required): one of standard, modified, whitney_lozinski"


def test_a_robot_has_dynamics_only_when_every_link_has_a_mass() -> None:
    assert RobotDescription.load("puma560").has_dynamics and RobotDescription.load("panda").has_dynamics
    assert not RobotDescription.load("stanford").has_dynamics
    data = puma_dict()
    data["links"][3]["mass"] = 0.0  # one massless link: A may be singular, g incomplete
    assert not RobotDescription.from_dict(data).has_dynamics
