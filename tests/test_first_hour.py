"""A new user's mistakes from the README walk-through (issue #22): each ends in exit 2 with one message
naming its true source and no traceback, before anything runs, or works."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from nasrem.config import load_config
from nasrem.errors import ConfigError, ConfigErrors

ROOT = Path(__file__).resolve().parents[1]


def nasrem(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "nasrem", *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def refused(proc: subprocess.CompletedProcess[str], *words: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    for w in words:
        assert w in proc.stderr, (w, proc.stderr)


def test_a_binary_file_as_config_or_robot_is_refused_naming_it(tmp_path: Path) -> None:
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"robot: puma560\n\xff\xfe\x00")
    refused(nasrem("run", str(binary), "--lockstep"), str(binary), "not a text file")
    refused(nasrem("robot", "check", str(binary)), "not a text file")


def test_a_key_given_twice_in_a_file_is_refused_with_both_lines(tmp_path: Path) -> None:
    path = tmp_path / "twice.yaml"
    path.write_text("robot: puma560\nrobot: panda\n")
    with pytest.raises(ConfigError, match="key 'robot' given twice \\(lines 1 and 2\\)"):
        load_config(path)


def test_a_folder_given_as_config_or_recording_says_so() -> None:
    refused(nasrem("run", "configs", "--lockstep"), "configs is a directory")
    refused(nasrem("replay", "configs"), "a directory, not a recording")


def test_outputs_into_a_missing_folder_are_refused_before_the_run(tmp_path: Path) -> None:
    missing = tmp_path / "no" / "such"
    refused(nasrem("run", "configs/puma.yaml", "--lockstep", "--summary", str(missing / "s.json")), "--summary")
    refused(nasrem("robot", "export", "puma560", "--mjcf", str(missing / "p.xml")), "--mjcf", "no such folder")


def test_the_examples_say_what_is_wrong_without_a_traceback() -> None:
    for example in ("examples/state_logger.py", "examples/pick_sequence.py"):
        proc = subprocess.run(
            [sys.executable, example, "no_such_run"], cwd=ROOT, capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 2 and "no live run 'no_such_run'" in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr


def test_an_unknown_key_is_reported_with_the_other_problems_and_the_section_it_is_not_in() -> None:
    with pytest.raises(ConfigErrors) as exc:
        load_config(ROOT / "configs" / "puma.yaml", ["td.gains.kv=abc", "servo.rat_hz=1"])
    assert [e.key for e in exc.value.errors] == ["servo.rat_hz", "td.gains.kv"]
    assert "unknown key 'rat_hz'; allowed under servo:" in str(exc.value)
    with pytest.raises(ConfigError, match="unknown key 'foo'; allowed at the top level: "):
        load_config(ROOT / "configs" / "puma.yaml", ["foo.bar=1"])
    with pytest.raises(ConfigError, match="unknown key 'gainz'; allowed under td: "):
        load_config(ROOT / "configs" / "puma.yaml", ["td.gainz.kp=1"])


@pytest.mark.parametrize(
    ("item", "said"),
    [
        ("=3", "--set: expected KEY=VALUE, got '=3'"),
        ("td.gains.kp", "--set: expected KEY=VALUE, got 'td.gains.kp'"),  # (once, not --set: --set:)
        ("td.gains.kp=fast", "expected a number or a list of numbers, got 'fast'"),
    ],
)
def test_a_malformed_set_names_what_is_expected(item: str, said: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(ROOT / "configs" / "puma.yaml", [item])
    assert said in str(exc.value) and "--set: --set:" not in str(exc.value), str(exc.value)


def test_set_robot_key_works_on_a_robot_given_by_name() -> None:
    """README: ``--set robot.KEY=...``; on puma.yaml's ``robot: puma560`` it is that robot's mapping form."""
    cfg = load_config(ROOT / "configs" / "puma.yaml", ["robot.tool={xyz: [0, 0, 0.1], rpy: [0, 0, 0]}"])
    assert cfg["robot"]["description"] == "puma560" and cfg["robot"]["tool"]["xyz"] == [0, 0, 0.1]


def test_robot_check_chain_options_on_a_robot_yaml_name_the_option() -> None:
    refused(nasrem("robot", "check", "puma560", "--tip-link", "foo"), "--tip-link", "URDF or MJCF")


def test_every_problem_of_one_link_is_reported_at_once(tmp_path: Path) -> None:
    """A new robot's first link with four mistakes: four lines (before, only the first)."""
    from nasrem.description.robot_description import RobotDescription

    path = tmp_path / "arm.yaml"
    path.write_text(
        "name: arm\nconvention: standard\nlinks:\n"
        "  - {joint: rotational, a: 40cm, alfa: 0, d: 0, theta: 0, limits: [1, -1]}\n"
    )
    with pytest.raises(ConfigErrors) as exc:
        RobotDescription.load(path)
    keys = [e.key for e in exc.value.errors]
    assert keys == ["links[0].alfa", "links[0].alpha", "links[0].joint", "links[0].a", "links[0].limits"], keys
