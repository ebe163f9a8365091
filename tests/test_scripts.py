"""The command-line entry points: ``python -m nasrem``, the scripts in ``scripts/``, and the rule that
the modules behind the commands (:mod:`nasrem.bench`, :mod:`nasrem.soak`) have no ``main()`` and do
not import :mod:`nasrem.cli` (the command table lives there alone).

Each check runs in a fresh interpreter, so what is imported is what a user's command imports.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from nasrem.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "scripts").glob("*.py"))
COMMANDS = ["robot", "run", "clean", "inspect", "set", "stop", "teleop", "soak", "bench", "replay", "bridge"]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_there_are_scripts() -> None:
    assert SCRIPTS, "no scripts/*.py found"


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.name for s in SCRIPTS])
def test_every_script_answers_help(script: Path) -> None:
    proc = _run(str(script), "--help")
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "usage:" in proc.stdout.lower() or script.stem in proc.stdout


def test_bench_script_is_nasrem_bench() -> None:
    """``scripts/bench.py`` goes through the command line: its errors are the CLI's (one line, exit 2)."""
    proc = _run(str(ROOT / "scripts" / "bench.py"), "no/such.yaml")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no such config file" in lines[0], proc.stderr
    assert "usage: nasrem bench" in _run(str(ROOT / "scripts" / "bench.py"), "--help").stdout


def test_soak_long_dry_run_prints_the_soak_command() -> None:
    proc = _run(str(ROOT / "scripts" / "soak_long.py"), "--duration", "120", "--dry-run")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("nasrem soak ") and "--fault kill:" in proc.stdout


def test_python_m_nasrem_help_lists_the_commands() -> None:
    proc = _run("-m", "nasrem", "--help")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: nasrem")
    listed = [line.split()[0] for line in proc.stdout.splitlines() if line[:4] == "    " and line[4:5].strip()]
    assert listed == COMMANDS


def test_python_m_nasrem_is_the_console_script(capsys: pytest.CaptureFixture[str]) -> None:
    """``python -m nasrem`` runs :func:`nasrem.cli.main`: same output, same exit codes."""
    proc = _run("-m", "nasrem", "robot", "list")
    assert main(["robot", "list"]) == 0
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == capsys.readouterr().out
    bad = _run("-m", "nasrem", "robot", "export", "no_such_robot")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_bench_and_soak_have_no_main_and_do_not_import_the_cli() -> None:
    code = (
        "import sys, nasrem.bench, nasrem.soak\n"
        "print(hasattr(nasrem.bench, 'main'), hasattr(nasrem.soak, 'main'), 'nasrem.cli' in sys.modules)\n"
    )
    proc = _run("-c", code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["False", "False", "False"]
