"""The small commands a new user meets first: --version, set, teleop, inspect; each says what it does.

A live segment here is one this test process creates with a node set's layout (no node runs on it), so
"no answer" and "a live run" are deterministic; the inspect test starts a real lockstep run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from nasrem.cli import main
from nasrem.config import load_config
from nasrem.gds.cleanup import list_segments
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.nodeset import build_node_layout
from nasrem.operator.set_command import EXIT_NO_ANSWER

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture
def idle_run() -> Iterator[GlobalDataSystem]:
    """A live segment with the node set's layout of the teleoperation demo, and no node answering."""
    gds = GlobalDataSystem.create(build_node_layout(load_config(CONFIGS / "puma_teleop.yaml")))
    try:
        yield gds
    finally:
        gds.close()


# ---- nasrem set: no answer is not NO_DATA ----------------------------------------------------------------
def test_set_without_an_answer_says_so_and_exits_with_its_own_code(idle_run: GlobalDataSystem, capsys) -> None:
    code = main(["set", "--segment", idle_run.name, "--timeout", "0.001", "td.gains.kp=100"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == EXIT_NO_ANSWER == 3
    assert out == [
        "td.gains.kp: NO ANSWER: no answer from the command interface (l2) within 0.001 s; the request may "
        "still be applied: check l2.state with nasrem inspect"
    ]
    # The request was written to the client's slot: the command interface, had it been slow rather than
    # absent, would still forward it to its owner.
    r = idle_run.reader("l2.client0")
    v = r.new_value()
    assert r.read(v).seq and v["key"].item() == b"td.gains.kp" and v["value"].item() == b"100"


def test_set_documents_its_exit_codes() -> None:
    proc = subprocess.run([sys.executable, "-m", "nasrem.cli", "set", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0
    assert "3 no answer within --timeout" in " ".join(proc.stdout.split())


# ---- nasrem teleop: a terminal is needed --------------------------------------------------------------------
def test_teleop_without_a_terminal_exits_2_with_one_line(idle_run: GlobalDataSystem) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "nasrem.cli", "teleop", "--segment", idle_run.name],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "terminal" in lines[0], proc.stderr


# ---- nasrem inspect: the only live run, as nasrem set -----------------------------------------------------
def only_segments_of(monkeypatch: pytest.MonkeyPatch, pids: set[int]) -> None:
    """Let inspect see only the segments created by ``pids`` (other runs on the host are not this test's)."""
    import nasrem.gds.inspect as inspect_module

    def mine() -> list:
        return [s for s in list_segments() if s.header is not None and s.header.creator_pid in pids]

    monkeypatch.setattr(inspect_module, "list_segments", mine)


@pytest.mark.slow
def test_inspect_without_a_name_shows_the_records_of_the_only_live_run(monkeypatch, capsys) -> None:
    """A lockstep run (an hour of simulated time, stopped with Ctrl-C once inspected) in a subprocess."""
    cmd = [sys.executable, "-m", "nasrem.cli", "run", str(CONFIGS / "puma.yaml"), "--lockstep", "--duration", "3600"]
    proc = subprocess.Popen([*cmd, "--rerun", "off", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        only_segments_of(monkeypatch, {proc.pid})
        segment = None
        deadline = time.monotonic() + 120  # a liveness bound, not a speed one
        while segment is None and time.monotonic() < deadline and proc.poll() is None:
            # The segment once its header is complete (the file exists before: inspect skips it then).
            names = [s.name for s in list_segments() if s.header is not None and s.header.creator_pid == proc.pid]
            segment = names[0] if names else None
            time.sleep(0.1)
        assert segment, f"the run did not create its segment: {proc.stderr.read() if proc.poll() is not None else ''}"
        assert main(["inspect", "--once"]) == 0
        snapshot = capsys.readouterr().out
        assert snapshot.startswith(f"{segment}  run ")
        assert "hw.sensors  [" in snapshot and "td.command  [" in snapshot and "stats.executor  [" in snapshot
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_inspect_without_a_name_and_no_single_live_run_lists_and_says_why(idle_run, monkeypatch, capsys) -> None:
    only_segments_of(monkeypatch, set())
    assert main(["inspect", "--once"]) == 1  # nothing to inspect, as set and stop say
    assert capsys.readouterr().out.strip().splitlines()[-1] == (
        "nasrem inspect: no live run (start one with 'nasrem run CONFIG')"
    )
    other = GlobalDataSystem.create(idle_run.layout)
    try:
        only_segments_of(monkeypatch, {os.getpid()})  # this process created both
        assert main(["inspect", "--once"]) == 0
        out = capsys.readouterr().out
        assert idle_run.name in out and other.name in out
        assert (
            out.strip().splitlines()[-1] == "nasrem inspect: 2 runs are live: choose one with 'nasrem inspect SEGMENT'"
        )
    finally:
        other.close()


# ---- nasrem --version ---------------------------------------------------------------------------------------
def test_version_prints_the_package_version() -> None:
    from importlib.metadata import version

    proc = subprocess.run([sys.executable, "-m", "nasrem", "--version"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"nasrem {version('nasrem')}"
