"""The Zenoh bridge: a run's records and commands for other machines, read-only by default, refusing
to open the arm to the network without authentication and access control.

Two processes on loopback stand in for two hosts: the run with its bridge (``nasrem run ...
--bridge zenoh``) and a client process (``nasrem.connect("zenoh:tcp/127.0.0.1:PORT")``).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from test_l2_commands import stop_run

from nasrem.bridge.payload import RECORD_SCHEMA, SchemaMismatch, check_schema, record_document
from nasrem.bridge.settings import check_bridge, endpoint_host
from nasrem.cli import main
from nasrem.config import load_config
from nasrem.config.validation import validate_section
from nasrem.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
IDLE = ROOT / "configs" / "puma_idle.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def settings(**over: object) -> dict:
    return validate_section("bridge", over)


# ---- who may command the arm -------------------------------------------------------------------------------
def test_the_default_bridge_is_loopback_and_read_only() -> None:
    s = settings()
    assert s["commands"] is False and all(endpoint_host(e) in ("127.0.0.1", "::1") for e in s["listen"])
    check_bridge(s)


def test_commands_on_a_network_address_need_authentication_and_access_control(tmp_path: Path) -> None:
    exposed = {"listen": ["tcp/0.0.0.0:7447"], "commands": True}
    with pytest.raises(ConfigError, match=r"bridge\.listen.*tcp/0\.0\.0\.0:7447 is not loopback.*authentication"):
        check_bridge(settings(**exposed))
    check_bridge(settings(listen=["tcp/0.0.0.0:7447"]))  # read-only: exposed, but nobody can move the arm
    users = tmp_path / "users.txt"
    users.write_text("alice:secret\n")
    auth = {"dictionary_file": str(users), "user": None, "password": None}
    with pytest.raises(ConfigError, match="access-control rules"):
        check_bridge(settings(**exposed, auth=auth))
    check_bridge(settings(**exposed, auth=auth, access_control={"enabled": True, "default_permission": "deny"}))


def test_a_run_that_would_open_the_arm_to_the_network_refuses_to_start(capsys) -> None:
    code = main(
        ["run", str(IDLE), "--lockstep", "--duration", "1", "--rerun", "off", "--bridge", "zenoh",
         "--set", "bridge.listen=[tcp/0.0.0.0:7447]", "--set", "bridge.commands=true"]
    )  # fmt: skip
    assert code == 2
    assert "bridge.listen" in capsys.readouterr().err


def test_a_record_document_is_plain_json_with_its_schema() -> None:
    cfg = load_config(IDLE)
    from nasrem.interfaces.records import record_dtypes

    value = np.zeros((), dtype=record_dtypes(cfg["dof"])["sp.joint_state"])
    value["q"] = [0.1, 0.2, 0.3, 0.4, 0.5, np.nan]
    doc = json.loads(json.dumps(record_document("r1", "sp.joint_state", value, 4, 2, 1000, 0)))
    assert doc["schema"] == RECORD_SCHEMA and doc["fields"]["q"] == [0.1, 0.2, 0.3, 0.4, 0.5, None]
    with pytest.raises(SchemaMismatch, match=r"the peer speaks nasrem.record/2, this side nasrem.record/1"):
        check_schema({**doc, "schema": "nasrem.record/2"}, RECORD_SCHEMA)


# ---- a run with its bridge, and a client on another "host" --------------------------------------------------
def _segments() -> set[str]:
    return {n for n in os.listdir("/dev/shm") if n.startswith("nasrem_")}


@contextmanager
def bridged_run(port: int, *sets: str, summary: Path | None = None, config: Path = IDLE) -> Iterator[subprocess.Popen]:
    before = _segments()
    args = [sys.executable, "-m", "nasrem", "run", str(config), "--lockstep", "--duration", "400", "--rerun", "off",
            "--quiet", "--bridge", "zenoh", "--set", f"bridge.listen=[tcp/127.0.0.1:{port}]"]  # fmt: skip
    if summary is not None:
        args += ["--summary", str(summary)]
    for s in sets:
        args += ["--set", s]
    run = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield run
    finally:
        stop_run(run)
        # nothing left in /dev/shm: no segment of this run (its supervisor's pid names it: other runs on the
        # host are not this test's), no Zenoh memory
        assert {n for n in _segments() - before if n.startswith(f"nasrem_{run.pid}_")} == set()
        assert not [n for n in os.listdir("/dev/shm") if n.endswith(".zenoh")]


def remote(code: str, port: int, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``code`` in a process of its own: ``ENDPOINT`` is the bridge's address."""
    return subprocess.run(
        [sys.executable, "-c", f"ENDPOINT = 'zenoh:tcp/127.0.0.1:{port}'\n" + code, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def remote_process(code: str, port: int) -> subprocess.Popen[str]:
    """``code`` started in a process of its own (see :func:`remote`), its output piped."""
    return subprocess.Popen(
        [sys.executable, "-c", f"ENDPOINT = 'zenoh:tcp/127.0.0.1:{port}'\n" + code],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


CONNECT = """
import sys, time, json, numpy as np, nasrem
from nasrem.client.local import ClientError
def connect(**kw):
    for _ in range(600):  # the run and its bridge may still be starting
        try:
            arm = nasrem.connect(ENDPOINT, **kw)
            if arm.state().mode == "running":
                return arm
            arm.close()
        except ClientError:
            pass
        time.sleep(0.1)
    raise SystemExit("no bridge")
"""

MOVE_AND_CHECK = (
    CONNECT
    + """
arm = connect(name="planner")
q = arm.state().q
cmd = arm.move_joints(q + 0.2, duration=2.0)
print("first", cmd.status, flush=True)
print("final", cmd.wait(timeout=120), flush=True)
print("error", float(np.abs(arm.state().q - (q + 0.2)).max()), flush=True)
bad = arm.move_joints(q + np.array([3.5, 0, 0, 0, 0, 0]), duration=2.0)
print("bad", bad.status, flush=True)
time.sleep(0.5)
print("still", float(np.abs(arm.state().q - (q + 0.2)).max()), flush=True)
print("inspect", "sp.joint_state" in arm.inspect(), flush=True)
first = arm.move_joints(q + 0.2 + [0.1, 0.1, -0.1, 0.1, 0.1, 0.1], duration=1.0, blend=True)
joined = "joins command" in arm.move_joints(q + 0.2 + [0.2, 0.2, -0.2, 0.2, 0.2, 0.2], duration=1.0).message
print("blend", joined, first.wait(timeout=120), flush=True)
arm.close()
"""
)

PLAIN_ZENOH = """
import json, zenoh  # no nasrem: what a program in any language would do
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([ENDPOINT[len("zenoh:"):]]))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("transport/shared_memory/enabled", "false")  # (Zenoh's own memory would stay in /dev/shm)
s = zenoh.open(conf)
got = []
sub = s.declare_subscriber("nasrem/*/rec/sp.joint_state", lambda sample: got.append(
    (str(sample.encoding), json.loads(sample.payload.to_bytes()))))
import time
deadline = time.time() + 30
while len(got) < 5 and time.time() < deadline:
    time.sleep(0.05)
encoding, doc = got[-1]
print(encoding, doc["schema"], doc["record"], len(doc["fields"]["q"]), doc["fields"]["src_tick"] > 0, flush=True)
sub.undeclare()
s.close()
"""


@pytest.mark.slow
def test_a_remote_client_moves_the_idle_arm_over_zenoh() -> None:
    port = free_port()
    with bridged_run(port, "bridge.commands=true"):
        out = remote(MOVE_AND_CHECK, port)
        lines = dict(line.split(" ", 1) for line in out.stdout.strip().splitlines())
        assert out.returncode == 0, out.stdout + out.stderr
        assert lines["first"] in ("accepted", "active") and lines["final"] == "done"
        assert float(lines["error"]) < 5e-3
        assert lines["bad"].startswith("rejected: the goal: joint 1 at 3.5 is outside its limits")
        assert float(lines["still"]) < 5e-3 and lines["inspect"] == "True"
        assert lines["blend"] == "True done"  # blend travels over Zenoh
        # A program that is not nasrem decodes a record with Zenoh and a JSON parser.
        plain = remote(PLAIN_ZENOH, port)
        assert plain.returncode == 0, plain.stderr
        assert plain.stdout.split() == [
            "application/json;nasrem.record/1",
            "nasrem.record/1",
            "sp.joint_state",
            "6",
            "True",
        ]
        # nasrem inspect takes the same address.
        inspect = subprocess.run(
            [sys.executable, "-m", "nasrem", "inspect", f"zenoh:tcp/127.0.0.1:{port}", "--once"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert inspect.returncode == 0, inspect.stderr
        assert "sp.joint_state" in inspect.stdout and "l2.state" in inspect.stdout


DOOMED = (
    CONNECT
    + """
arm = connect(name="doomed")
q = arm.state().q
cmd = arm.move_joints(q + 0.2, duration=3.0)
print(cmd.id, cmd.status, flush=True)
time.sleep(300)
"""
)

SECOND = (
    CONNECT
    + """
arm = connect(name="second")
q = arm.state().q
print("busy", arm.move_joints(q, duration=1.0).status, flush=True)
import subprocess
deadline = time.time() + 60
while time.time() < deadline and arm.state().lease_holder:  # the first client's token vanishes
    time.sleep(0.05)
print("freed", arm.state().lease_holder == "", flush=True)
print("moved", arm.move_joints(arm.state().q - 0.1, duration=1.0).wait(120), flush=True)
"""
)


@pytest.mark.slow
def test_a_second_remote_client_is_busy_and_a_killed_ones_lease_is_freed() -> None:
    port = free_port()
    with bridged_run(port, "bridge.commands=true"):
        doomed = remote_process(DOOMED, port)
        assert doomed.stdout is not None
        _, status = doomed.stdout.readline().split()
        assert status in ("accepted", "active")
        second = remote_process(SECOND, port)
        assert second.stdout is not None
        assert second.stdout.readline().strip() == "busy rejected: busy (held by doomed (zenoh))"
        doomed.send_signal(signal.SIGKILL)
        doomed.wait()
        out, err = second.communicate(timeout=180)
        assert second.returncode == 0, err
        assert out.split() == ["freed", "True", "moved", "done"]


READ_ONLY = (
    CONNECT
    + """
arm = connect()
q = arm.state().q
print(arm.move_joints(q + 0.2, duration=1.0).status, flush=True)
print(arm.set("td.gains.kp", 300), flush=True)
time.sleep(1.0)
print(float(np.abs(arm.state().q - q).max()) < 2e-3, flush=True)
"""
)


@pytest.mark.slow
def test_without_commands_on_the_bridge_refuses_to_move_the_arm() -> None:
    port = free_port()
    with bridged_run(port):
        out = remote(READ_ONLY, port)
        lines = out.stdout.strip().splitlines()
        assert out.returncode == 0, out.stderr
        assert lines[0].startswith("rejected: the bridge is read-only (bridge.commands: false)")
        assert lines[1].startswith("rejected: the bridge is read-only")
        assert lines[2] == "True"


AUTH = """
import nasrem, time
from nasrem.client.local import ClientError
for _ in range(600):  # once the bridge is up
    try:
        arm = nasrem.connect(ENDPOINT, user="alice", password="secret")
        break
    except ClientError:
        time.sleep(0.1)
print("with credentials", arm.state().mode)
try:
    nasrem.connect(ENDPOINT)
    print("connected without credentials")
except ClientError as exc:
    print("refused" if str(exc).startswith("cannot reach a nasrem bridge at tcp/127.0.0.1:") else str(exc))
"""


@pytest.mark.slow
def test_with_authentication_configured_a_peer_without_credentials_is_refused(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("alice:secret\n")
    port = free_port()
    with bridged_run(port, f"bridge.auth.dictionary_file={users}"):
        out = remote(AUTH, port)
        assert out.returncode == 0, out.stderr
        lines = out.stdout.strip().splitlines()
        assert lines[0] == "with credentials running"
        assert lines[1] == "refused"


HOLD_LEASE = (
    CONNECT
    + """
arm = connect(name="holder")
print(arm.take_lease(), flush=True)
time.sleep(300)
"""
)

MOVE_AFTER = (
    CONNECT
    + """
arm = connect(name="after")
deadline = time.time() + 60
while arm.state().lease_holder and time.time() < deadline:
    time.sleep(0.05)
print("freed", arm.state().lease_holder == "", flush=True)
print("moved", arm.move_joints(arm.state().q + 0.1, duration=1.0).wait(120), flush=True)
arm.close()
"""
)


def _bridge_pids() -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"nasrem" in cmd and b"bridge" in cmd and b"--segment" in cmd:
                pids.append(int(entry))
    return pids


@pytest.mark.slow
def test_a_bridge_killed_with_sigkill_frees_its_leases_and_is_started_again(tmp_path: Path) -> None:
    port = free_port()
    summary = tmp_path / "summary.json"
    with bridged_run(port, "bridge.commands=true", summary=summary) as run:
        holder = remote_process(HOLD_LEASE, port)
        try:
            assert holder.stdout is not None and holder.stdout.readline().strip() == "ok"
            (pid,) = _bridge_pids()
            os.kill(pid, signal.SIGKILL)
            # Its slot's lock went with it: the lease is freed; nasrem run starts the bridge again.
            out = remote(MOVE_AFTER, port)
            assert out.returncode == 0, out.stderr
            assert out.stdout.split() == ["freed", "True", "moved", "done"]
            assert len(_bridge_pids()) == 1 and _bridge_pids()[0] != pid
        finally:
            holder.kill()
            holder.wait()
        run.send_signal(signal.SIGINT)
        run.wait(60)
    s = json.loads(summary.read_text())
    assert s["exit_code"] == 0 and s["bridge"]["restarts"] == 1 and s["bridge"]["exits"] == [-9]


@pytest.mark.slow
def test_nasrem_bridge_attaches_to_a_live_run(tmp_path: Path) -> None:
    """``nasrem bridge`` serves a run started without ``--bridge``; it ends when the run does."""
    port = free_port()
    before = _segments()
    run = subprocess.Popen(
        [sys.executable, "-m", "nasrem", "run", str(IDLE), "--lockstep", "--duration", "400", "--rerun", "off",
         "--quiet", "--idle"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    bridge = None

    def of_this_run() -> set[str]:  # (other runs on the host are not this test's)
        return {n for n in _segments() - before if n.startswith(f"nasrem_{run.pid}_")}

    try:
        deadline = time.monotonic() + 60
        while len(of_this_run()) != 1 and time.monotonic() < deadline:
            time.sleep(0.1)
        (segment,) = of_this_run()
        bridge = subprocess.Popen(
            [sys.executable, "-m", "nasrem", "bridge", "--segment", segment,
             "--set", f"bridge.listen=[tcp/127.0.0.1:{port}]"],
            cwd=ROOT,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        out = remote(READ_ONLY, port)
        assert out.returncode == 0, out.stderr
        assert out.stdout.splitlines()[0].startswith("rejected: the bridge is read-only")
        run.send_signal(signal.SIGINT)
        run.wait(60)
        bridge.wait(30)  # the run's end ends the bridge
        assert bridge.returncode == 0
    finally:
        for p in (run, bridge):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert of_this_run() == set()


ACL = {
    "enabled": True,
    "default_permission": "deny",
    "rules": [
        {"id": "all", "permission": "allow", "flows": ["ingress", "egress"], "key_exprs": ["nasrem/**"],
         "messages": ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                      "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]},
        {"id": "no-commands", "permission": "deny", "flows": ["ingress"], "messages": ["query"],
         "key_exprs": ["nasrem/*/query/command"]},
    ],
    "subjects": [{"id": "users", "usernames": ["alice", "bob"]}, {"id": "viewers", "usernames": ["bob"]}],
    "policies": [{"rules": ["all"], "subjects": ["users"]}, {"rules": ["no-commands"], "subjects": ["viewers"]}],
}  # fmt: skip

ACL_CLIENTS = """
import json, time, numpy as np, nasrem
from nasrem.bridge.payload import command_request, dumps
from nasrem.client.local import ClientError
for _ in range(600):
    try:
        alice = nasrem.connect(ENDPOINT, name="alice", user="alice", password="a")
        if alice.state().mode == "running":
            break
    except ClientError:
        time.sleep(0.1)
q = alice.state().q
print("alice", alice.move_joints(q + 0.1, duration=1.0).wait(60), flush=True)
bob = nasrem.connect(ENDPOINT, name="bob", user="bob", password="b")
print("bob reads", bob.state().mode, flush=True)
ask = dumps(command_request("bob", "move_joints", q=(q - 0.1).tolist(), duration=1.0))
replies = list(bob.session.get(bob.prefix + "/query/command", payload=ask, timeout=2.0))
time.sleep(0.5)
stayed = float(np.abs(bob.state().q - (q + 0.1)).max()) < 2e-3
print("bob commands", len([r for r in replies if r.ok is not None]), stayed)
alice.close()
bob.close()
"""


@pytest.mark.slow
def test_access_control_lets_one_user_command_and_another_only_read(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("alice:a\nbob:b\n")
    port = free_port()
    with bridged_run(
        port,
        "bridge.commands=true",
        f"bridge.auth.dictionary_file={users}",
        f"bridge.access_control={json.dumps(ACL)}",
    ):
        out = remote(ACL_CLIENTS, port)
        assert out.returncode == 0, out.stderr
        assert out.stdout.split("\n")[:3] == ["alice done", "bob reads running", "bob commands 0 True"]


PRESS_OVER_ZENOH = (
    CONNECT
    + """
arm = connect(name="presser")
start = np.array(arm.read("td.progress")["plan_end_T"], dtype=float).reshape(4, 4)
above = start.copy()
above[2, 3] -= 0.04
print("down", arm.move_pose(above, duration=1.5).wait(120), flush=True)
print("bad", arm.force_segment(limit_n=100.0).status, flush=True)
seg = arm.force_segment(set_point_n=15.0, slide_m=[0.03, 0.0, 0.0])
print("segment", seg.wait(180), flush=True)
print("up", arm.move_pose(start, duration=1.5).wait(120), flush=True)
"""
)


def test_a_remote_client_presses_with_a_force_segment_over_zenoh() -> None:
    port = free_port()
    with bridged_run(port, "bridge.commands=true", config=ROOT / "configs" / "puma_force_idle.yaml"):
        out = remote(PRESS_OVER_ZENOH, port, timeout=300)
        assert out.returncode == 0, out.stdout + out.stderr
        lines = dict(line.split(" ", 1) for line in out.stdout.strip().splitlines())
        assert lines["down"] == "done" and lines["segment"] == "done" and lines["up"] == "done", out.stdout
        assert lines["bad"].startswith("rejected: td.force.limit_n: the run's safety limit")
