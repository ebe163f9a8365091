"""The README's commands do what it says: each `nasrem run` variation runs (in lockstep, briefly) with
the settings it names, `robot export` writes files MuJoCo and Pinocchio load, `clean` answers, and the
Python API block runs as written. The real-time soak and the bench are `make soak`'s (they take minutes).
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"^```(\w*)\n(.*?)^```", README, re.S | re.M)


def commands(prefix: str) -> list[list[str]]:
    """The README's shell lines that start with ``.venv/bin/nasrem <prefix>``, comments stripped."""
    out = []
    for lang, body in BLOCKS:
        if lang != "sh":
            continue
        for line in body.replace("\\\n", " ").splitlines():
            line = line.split("  #", 1)[0].strip()
            if line.startswith(f".venv/bin/nasrem {prefix}"):
                out.append(shlex.split(line)[1:])
    return out


def nasrem(args: list[str], cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "nasrem", *args], cwd=cwd, capture_output=True, text=True, timeout=300)


RUNS = commands("run ")


def test_the_readme_lists_run_variations() -> None:
    assert len(RUNS) >= 5 and all(a[0] == "run" and a[1].startswith("configs/") for a in RUNS)


@pytest.mark.slow
@pytest.mark.parametrize("args", RUNS, ids=[" ".join(a[1:]) for a in RUNS])
def test_each_run_variation_runs_with_the_settings_it_names(args: list[str], tmp_path: Path) -> None:
    summary = tmp_path / "s.json"
    args = [str(tmp_path / Path(a).name) if i and args[i - 1] == "--record" else a for i, a in enumerate(args)]
    extra = ["--duration", "0.3", "--rerun", "off", "--quiet", "--summary", str(summary)]
    if "--lockstep" not in args:
        extra.append("--lockstep")
    proc = nasrem([*args, *extra])
    assert proc.returncode == 0, proc.stderr
    s = json.loads(summary.read_text())
    assert s["mode"] == "lockstep" and s["config"].endswith(args[1])
    sets = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    assert s["overrides"] == sets
    for item in sets:
        key, value = item.split("=", 1)
        if key == "td.servo_algorithm":
            assert s["servo_algorithm"] == value
        if key == "wm.dynamics.period_s":
            assert s["dynamics_period_s"] == pytest.approx(float(value))


@pytest.mark.slow
def test_the_readme_replay_commands_do_what_they_say(tmp_path: Path) -> None:
    """Record as the README says, then each of its replays: identical as recorded, different with a change."""
    (record,) = [a for a in RUNS if "--record" in a]
    name = record[record.index("--record") + 1]
    recording = tmp_path / name
    record = [str(recording) if a == name else a for a in record]
    assert nasrem([*record, "--duration", "0.3", "--rerun", "off", "--quiet"]).returncode == 0
    replays = commands("replay ")
    assert len(replays) >= 3
    for args in replays:
        summary = tmp_path / "s.json"
        args = [str(recording) if a == name else a for a in args if a not in ("--summary", "s.json")]
        proc = nasrem([*args, "--quiet", "--summary", str(summary)])
        assert proc.returncode == 0, proc.stderr
        identical = json.loads(summary.read_text())["replay"]["identical"]
        assert identical == ("--set" not in args), args


def test_robot_export_writes_files_mujoco_and_pinocchio_load(tmp_path: Path) -> None:
    (args,) = commands("robot export")
    args = [a.replace("/tmp/", f"{tmp_path}/") for a in args]
    proc = nasrem(args)
    assert proc.returncode == 0, proc.stderr
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "p.xml"))
    assert model.nv == 6
    assert pin.buildModelFromUrdf(str(tmp_path / "p.urdf")).nv == 6


def test_clean_answers() -> None:
    (args,) = commands("clean")
    proc = nasrem([*args, "--dry-run"])
    assert proc.returncode == 0, proc.stderr
    assert "orphaned segment(s)" in proc.stdout


def test_the_python_api_block_runs_as_written() -> None:
    (code,) = [body for lang, body in BLOCKS if lang == "python" and "load_robot" in body]
    scope: dict[str, object] = {"q": np.zeros(6), "qd": np.full(6, 0.1), "qdd": np.full(6, 0.2)}
    exec(compile(code, "README.md", "exec"), scope)
    robot = scope["robot"]
    assert robot.forward_kinematics(np.zeros(6)).shape == (4, 4)  # type: ignore[attr-defined]
    assert robot.jacobian(np.zeros(6), frame="world").shape == (6, 6)  # type: ignore[attr-defined]


def test_the_client_block_runs_as_written_against_an_idle_run(capsys: pytest.CaptureFixture[str]) -> None:
    """README "Commanding the arm from a program": every line against the idle PUMA (stepped in this process)."""
    from test_l2_commands import Q0, idle_config, stepped

    (code,) = [body for lang, body in BLOCKS if lang == "python" and "arm.move_joints(" in body]
    q1, q2 = Q0 + 0.1, Q0 - 0.05
    scope: dict[str, object] = {"np": np, "q1": q1, "q2": q2}
    with stepped(idle_config()):
        exec(compile(code, "README.md", "exec"), scope)
    assert scope["s"].q.shape == (6,)  # type: ignore[attr-defined]
    assert capsys.readouterr().out.strip() == "done"  # print(cmd.wait(timeout=10))
    assert scope["rec"]["q"].shape == (6,)  # type: ignore[index]


def test_the_force_segment_block_runs_as_written_against_the_force_idle_run(capsys: pytest.CaptureFixture[str]) -> None:
    """README "Contact: force segments": the block against configs/puma_force_idle.yaml (stepped here)."""
    from test_force_segments import force_idle
    from test_l2_commands import stepped

    (code,) = [body for lang, body in BLOCKS if lang == "python" and "arm.force_segment(" in body]
    with stepped(force_idle()):
        exec(compile(code, "README.md", "exec"), {})
    assert capsys.readouterr().out.strip() == "done"  # print(seg.wait(60))


def test_the_readme_counts_the_demos_node_processes() -> None:
    """The README's "starts nine node processes (ten with obstacles, ...)": the node set of puma.yaml."""
    from nasrem.config import load_config
    from nasrem.nodeset import build_node_specs

    words = {"eight": 8, "nine": 9, "ten": 10, "eleven": 11}
    said, with_obstacles = re.search(r"starts (\w+) node processes \((\w+) with obstacles", README).groups()
    cfg = load_config(ROOT / "configs" / "puma.yaml")
    assert words[said] == len(build_node_specs(cfg))
    cfg["obstacles"] = [{"center": [0.5, 0.0, 0.5], "radius": 0.1, "eta": 1.0, "rho0": 0.2}]
    assert words[with_obstacles] == len(build_node_specs(cfg))
