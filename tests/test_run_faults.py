"""`nasrem run` when its supervisor is killed, and the tools a user reaches for: inspect and clean."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nasrem.cli import main
from nasrem.gds.cleanup import find_orphans

ROOT = Path(__file__).resolve().parents[1]


def _children_of(pid: int) -> list[int]:
    """Every descendant of ``pid`` (the nodes are children of the run's fork server, its child)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        out += kids
        frontier += kids
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.slow
def test_kill_9_of_nasrem_run_children_exit_and_clean_removes_the_segment(capsys) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "nasrem.cli", "run", str(ROOT / "configs" / "puma.yaml"), "--duration", "0", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        segment = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and segment is None:
            names = [n for n in os.listdir("/dev/shm") if n.startswith(f"nasrem_{proc.pid}_")]
            segment = names[0] if names else None
            time.sleep(0.1)
        assert segment, "the run did not create its segment"
        # Wait until the node processes are up and cycling.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(_children_of(proc.pid)) < 6:
            time.sleep(0.1)
        time.sleep(1.0)
        assert main(["inspect", segment, "--once"]) == 0
        snapshot = capsys.readouterr().out
        assert "hw.sensors" in snapshot and "td.command" in snapshot and "stats.executor" in snapshot
        children = _children_of(proc.pid)
        assert len(children) >= 6
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        t0 = time.monotonic()
        # The parent-death signal reaches every node at once; exiting takes well under a second on an
        # idle machine (0.23 s measured), seconds when other work loads both cores (2.1 s seen during a
        # full test run): the check is that they go, not how fast (the 120 s are a liveness bound).
        while time.monotonic() - t0 < 120 and any(_alive(c) for c in children):
            time.sleep(0.05)
        assert not any(_alive(c) for c in children), "orphaned node processes kept running 120 s after"
        assert segment in {s.name for s in find_orphans(grace_s=0.0)}
        assert main(["clean"]) == 0
        assert f"removed {segment}" in capsys.readouterr().out
        assert not Path("/dev/shm", segment).exists()
    finally:
        if proc.poll() is None:
            proc.kill()
