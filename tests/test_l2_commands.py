"""The Level-2 command interface: commands checked before they are accepted, queued, carried out and
reported; one lease; sets that do not race; client slots the kernel frees.

Most tests run the node set in this process (lockstep, stepped by a thread) with clients of
:mod:`nasrem.client` beside it; the fault tests start a real ``nasrem run`` and client processes.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from nasrem.client.local import Arm
from nasrem.config import load_config
from nasrem.config.sections import run_sections
from nasrem.gds import futex
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.client_slots import ClientSlot, SlotWatch
from nasrem.interfaces.vocabulary import MAX_CLIENTS
from nasrem.l2.validation import CommandValidator, Rejected
from nasrem.nodeset import build_node_layout
from nasrem.td.command_plan import CommandPlan
from nasrem.td.plan_clock import PlanClock

ROOT = Path(__file__).resolve().parents[1]
IDLE = ROOT / "configs" / "puma_idle.yaml"
Q0 = np.array([0.0, -0.5, 0.5, 0.0, 0.8, 0.0])


def idle_config(*overrides: str) -> dict:
    cfg = load_config(IDLE, list(overrides))
    cfg["clock"] = "lockstep"
    return cfg


@contextmanager
def stepped(cfg: dict) -> Iterator[InProcessNodeSet]:
    """The node set in this process, stepped tick by tick on a thread of its own while the test's
    clients talk to it."""
    ns = InProcessNodeSet(cfg)
    stop = threading.Event()
    failure: list[BaseException] = []

    def loop() -> None:
        tick = 0
        try:
            while not stop.is_set():
                ns.step(tick)
                tick += 1
        except BaseException as exc:  # surfaced in the test
            failure.append(exc)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        yield ns
    finally:
        stop.set()
        th.join(timeout=30)
        ns.close()
    assert not failure, failure


def until(predicate, timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


# ---- the plan and its clock ------------------------------------------------------------------------------
def test_a_command_is_appended_to_the_plan_without_a_step() -> None:
    plan = CommandPlan([Q0.tolist()], [1.0], 0.0)
    goal = Q0 + 0.3
    t0 = plan.append(1, np.vstack([Q0, goal]), np.array([2.0]), s_now=5.0)
    assert t0 == 5.0  # the plan rested at its end: the command starts now
    for s in (4.999, 5.0, 5.001):
        plan.sample(s)
        assert np.allclose(plan.pos, Q0, atol=1e-8) and np.abs(plan.vel).max() < 1e-3
    plan.sample(7.0)
    assert np.allclose(plan.pos, goal) and not plan.vel.any()
    # The next starts where this one ends, whatever the plan's time when it is appended.
    t1 = plan.append(2, np.vstack([goal, Q0]), np.array([1.0]), s_now=6.0)
    assert t1 == 7.0
    ts = np.linspace(4.0, 9.0, 501)
    ref = plan.positions(ts)
    for t, row in zip(ts, ref, strict=True):
        plan.sample(float(t))
        assert np.allclose(plan.pos, row)
    steps = np.abs(np.diff(ref, axis=0)).max()
    assert steps < 0.3 * 1.875 / 1.0 * 0.01 + 1e-9  # no jump: at most the peak speed times the spacing


def test_a_blended_command_overlaps_the_one_before_without_a_stop() -> None:
    """A command blended in starts half a segment before the one before ends and the two are
    superposed: the set point keeps moving through the corner (never below 0.37 rad/s where a stop
    was), with no step in position, velocity or acceleration, and ends at the second goal half a
    segment sooner; one that comes after that start runs from rest after the first."""
    a, b = Q0 + 0.2, Q0 + 0.4
    plan = CommandPlan([Q0.tolist()], [1.0], 0.0)
    plan.append(1, np.vstack([Q0, a]), np.array([1.0]), s_now=2.0)
    t1 = plan.append(2, np.vstack([a, b]), np.array([1.0]), s_now=2.1, blend_in=True)
    assert t1 == 2.5 and plan.end_time == 3.5 and plan.blended_after(0) is not None
    ts = np.arange(1.9, 3.8, 0.001)
    rows = []
    for t in ts:
        plan.sample(float(t))
        rows.append(np.stack([plan.pos, plan.vel, plan.acc]).copy())
    pos, vel, acc = np.array(rows).transpose(1, 0, 2)
    corner = (ts >= 2.5) & (ts <= 3.0)  # the overlap, where the first alone would stop
    assert np.abs(vel[corner]).min() > 0.37 and np.abs(vel).max() <= 0.375 * 1.125 + 1e-9
    # Steps between 1 ms samples: at most the peak rate times the spacing (no jump).
    assert np.abs(np.diff(pos, axis=0)).max() < 0.43e-3
    assert np.abs(np.diff(vel, axis=0)).max() < 1.2e-3 and np.abs(np.diff(acc, axis=0)).max() < 0.02
    assert np.allclose(plan.positions(ts), pos, atol=1e-12) and np.allclose(pos[-1], b)
    # Too late: the plan is already past where the second would have started.
    late = CommandPlan([Q0.tolist()], [1.0], 0.0)
    late.append(1, np.vstack([Q0, a]), np.array([1.0]), s_now=2.0)
    assert late.append(2, np.vstack([a, b]), np.array([1.0]), s_now=2.6, blend_in=True) == 3.0
    assert late.blended_after(0) is None and late.end_time == 4.0


def test_the_plan_clock_brakes_to_rest_with_the_law_running_and_releases_again() -> None:
    pc = PlanClock(0.001, 6)
    for k in range(100):
        pc.advance(k)
    pc.brake(100, 200)
    rates = []
    for k in range(100, 400):
        pc.advance(k)
        rates.append(pc.rate)
    assert pc.braked and not pc.paused and not pc.stopped
    assert rates[-1] == 0.0 and all(a >= b for a, b in itertools.pairwise(rates))
    s_rest = pc.s
    pc.advance(400)
    assert pc.s == s_rest  # standing: the set point is fixed
    pc.pause()  # a hold of the executor meanwhile does not undo the commanded hold
    pc.resume(401, 10)
    pc.advance(401)
    assert pc.braked and pc.rate == 0.0
    pc.release(402, 100)
    for k in range(402, 600):
        pc.advance(k)
    assert pc.rate == 1.0 and pc.s > s_rest and not pc.braked
    pc.brake(600, 50)
    pc.stop(601, 50)  # a run's stop overrides a commanded hold
    pc.advance(601) if not pc.paused else None
    assert pc.stopped or pc.stopping


# ---- the checks before a command is accepted ---------------------------------------------------------------
def _validator(*overrides: str) -> CommandValidator:
    run = run_sections(idle_config(*overrides))
    return CommandValidator(run.robot, run.l2, run.plant, Q0)


@pytest.fixture(scope="module")
def validator() -> CommandValidator:
    return _validator()


def test_joint_limits_are_checked_at_the_goal_and_named(validator: CommandValidator) -> None:
    with pytest.raises(Rejected, match=r"joint 1 at 3\.5 is outside its limits \[-2\.793, 2\.793\]"):
        validator.move_joints(Q0, np.array([3.5, -0.5, 0.5, 0.0, 0.8, 0.0]), 2.0, 0.0)


def test_velocity_and_acceleration_limits_are_checked_along_the_path(validator: CommandValidator) -> None:
    with pytest.raises(Rejected, match=r"at 0\.\d+ s of the move: joint 1 at 3\.\d+/s, over its velocity limit 3"):
        validator.move_joints(Q0, Q0 + np.array([2.5, 0, 0, 0, 0, 0]), 1.3, 0.0)
    with pytest.raises(Rejected, match="over its acceleration limit"):
        validator.move_joints(Q0, Q0 + np.array([0.3, 0, 0, 0, 0, 0]), 0.2, 0.0)
    # From a speed: the shortest move within that share of the limits passes the same checks.
    checked = validator.move_joints(Q0, Q0 + np.array([0.1, 0.2, -0.5, 0.5, 0.5, 0.5]), 0.0, 1.0)
    assert checked.durations[0] == pytest.approx(max(1.875 * 0.5 / 3.0, np.sqrt(5.7735 * 0.5 / 20.0)))


def test_a_path_that_needs_more_torque_than_the_share_allowed_is_refused() -> None:
    tight = _validator("l2.torque_fraction=0.05")
    with pytest.raises(Rejected, match=r"joint \d needs [\d.]+ N m, over"):
        tight.move_joints(Q0, Q0 + 0.1, 2.0, 0.0)


def test_a_goal_in_the_floor_or_in_the_arm_itself_is_refused(validator: CommandValidator) -> None:
    # Shoulder back and elbow down: the wrist goes through the floor (the PUMA's shoulder is at 0.67 m).
    down = np.array([0.0, -0.7, -2.0, 0.0, 0.0, 0.0])
    with pytest.raises(Rejected, match=r"comes within .* mm of floor"):
        validator.move_joints(Q0, down, 4.0, 0.0)


def test_a_pose_goal_is_solved_along_the_straight_line_or_refused(validator: CommandValidator) -> None:
    T = np.eye(4)
    T[2, 3] = 0.05  # 5 cm along the tool's z
    checked = validator.move_pose(Q0, T, "tool", 1.0, 0.0)
    start = validator.kin.update_pose(Q0).copy()
    end = validator.kin.update_pose(checked.points[-1]).copy()
    assert np.allclose(end, start @ T, atol=1e-6)
    # Every intermediate point lies on the line (position), within the solver's tolerance.
    direction = (start @ T)[:3, 3] - start[:3, 3]
    for q in checked.points:
        p = validator.kin.update_pose(q)[:3, 3] - start[:3, 3]
        assert np.linalg.norm(np.cross(p, direction)) / np.linalg.norm(direction) < 1e-6
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.5]
    with pytest.raises(Rejected, match="out of reach"):
        validator.move_pose(Q0, far, "world", 2.0, 0.0)


# ---- client slots ------------------------------------------------------------------------------------------
def test_client_slots_are_exclusive_and_the_kernel_frees_a_dead_clients() -> None:
    gds = GlobalDataSystem.create(build_node_layout(idle_config()))
    try:
        holder = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import sys, time; from nasrem.interfaces.client_slots import ClientSlot; "
                f"s = ClientSlot.claim({gds.path!r}); print(s.index, flush=True); time.sleep(60)",
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert holder.stdout is not None and holder.stdout.readline().strip() == "0"
        watch = SlotWatch(gds.path)
        mine = ClientSlot.claim(gds.path)
        assert mine.index == 1 and watch.held(0) and watch.held(1) and not watch.held(2)
        holder.send_signal(signal.SIGKILL)
        holder.wait()
        assert not watch.held(0)  # the lock went with the process, however it ended
        again = ClientSlot.claim(gds.path)
        assert again.index == 0
        others = [ClientSlot.claim(gds.path) for _ in range(MAX_CLIENTS - 2)]
        with pytest.raises(Exception, match="client slots of the run are in use"):
            ClientSlot.claim(gds.path)
        for s in [mine, again, *others]:
            s.release()
        watch.close()
    finally:
        gds.close()


# ---- commands through the node set ------------------------------------------------------------------------
def test_a_client_moves_the_idle_arm_and_reads_back_its_goal() -> None:
    with stepped(idle_config()) as ns, Arm(ns.gds.name, name="mover") as arm:
        assert until(lambda: arm.state().mode == "running")
        start = arm.state().q
        cmd = arm.move_joints(start + 0.2, duration=2.0)
        assert cmd.status == "accepted" and cmd.id > 0
        assert cmd.wait(timeout=60) == "done"
        s = arm.state()
        assert np.abs(s.q - (start + 0.2)).max() < 5e-3
        assert s.lease_holder == "mover"
        # A goal outside the limits is rejected with its reason and the arm stays where it is.
        bad = arm.move_joints(start + np.array([3.5, 0, 0, 0, 0, 0]), duration=2.0)
        assert bad.status.startswith("rejected: the goal: joint 1 at")
        time.sleep(0.5)
        assert np.abs(arm.state().q - (start + 0.2)).max() < 5e-3


def test_commands_queue_and_follow_one_another_smoothly() -> None:
    with stepped(idle_config()) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running")
        start = arm.state().q
        hist = ns.gds.ring_reader("hist.servo", start="now")
        goals = [start + 0.2, start - 0.1, start]
        cmds = [arm.move_joints(g, duration=1.0) for g in goals]
        assert [c.status for c in cmds] == ["accepted"] * 3
        assert [c.wait(60) for c in cmds] == ["done"] * 3
        buf = hist.new_buffer(1 << 15)
        n, lost = hist.read_new(buf)
        q_d = buf["q_d"][:n]
        assert lost == 0 and n > 3000
        # No step in the set point where one command hands over to the next (peak speed 0.375 rad/s).
        assert np.abs(np.diff(q_d, axis=0)).max() < 0.6e-3
        assert np.abs(q_d[-1] - start).max() < 1e-9


def test_a_client_blends_one_move_into_the_next_and_a_blend_over_the_limits_runs_from_rest() -> None:
    with stepped(idle_config()) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running")
        start = arm.state().q
        hist = ns.gds.ring_reader("hist.servo", start="now")
        d = np.array([0.1, 0.1, -0.1, 0.1, -0.1, 0.1])  # [rad] within the limits from the idle start
        # A slow move first, so that the blended pair is queued well before the plan reaches it
        # (however fast the node set is stepped against this thread).
        away = arm.move_joints(start - d, duration=4.0)
        first = arm.move_joints(start, duration=1.0, blend=True)
        second = arm.move_joints(start + d, duration=1.0)
        assert first.status in ("accepted", "active") and "joins command" in second.message, second.message
        assert [away.wait(60), first.wait(60), second.wait(60)] == ["done"] * 3
        buf = hist.new_buffer(1 << 15)
        n, lost = hist.read_new(buf)
        forward = np.abs(buf["qd_d"][:n, 0]) > 1e-9
        forward &= buf["qd_d"][:n, 0] > 0  # the pair (the first move goes the other way)
        ticks = np.flatnonzero(forward)
        qd_d = buf["qd_d"][ticks[0] : ticks[-1] + 1, 0]
        # One motion of 1.5 s instead of two of 1 s with a stop between (peak 1.875 x 0.1 rad/s).
        assert lost == 0 and forward[ticks[0] : ticks[-1] + 1].all() and abs(len(qd_d) - 1500) <= 2
        assert qd_d[400:-400].min() > 0.17
        assert np.abs(arm.state().q - (start + d)).max() < 5e-3
        # Near the velocity limit (the wrist's last joint at 2.85 of its 3 rad/s) the overlap would need
        # 1.125 times as much: the next move is accepted from rest, and says why.
        wrist = np.array([0, 0, 0, 0, 0, 0.76])
        here = arm.state().q
        fast = arm.move_joints(here + wrist, duration=0.5, blend=True)
        back = arm.move_joints(here + 2 * wrist, duration=0.5)
        assert (
            fast.status in ("accepted", "active") and "not blended" in back.message and "velocity limit" in back.message
        )
        assert [fast.wait(60), back.wait(60)] == ["done", "done"]


def test_a_second_client_is_busy_until_it_takes_over_and_a_closed_clients_lease_is_freed() -> None:
    with stepped(idle_config()) as ns, Arm(ns.gds.name, name="first") as a, Arm(ns.gds.name, name="second") as b:
        assert until(lambda: a.state().mode == "running")
        q = a.state().q
        assert a.move_joints(q + 0.05, duration=0.5).wait(30) == "done"
        busy = b.move_joints(q, duration=0.5)
        assert busy.status == "rejected: busy (held by first)"
        assert b.set("td.gains.kp", 350).startswith("error: busy (held by first)")
        assert b.take_lease(take_over=True) == "ok"
        assert b.move_joints(q, duration=0.5).wait(30) == "done"
        assert a.move_joints(q, duration=0.5).status == "rejected: busy (held by second)"
        b.close()  # its slot, and with it the lease, is given back
        assert until(lambda: a.state().lease_holder == "")
        assert a.move_joints(q + 0.05, duration=0.5).wait(30) == "done"


def test_hold_stands_the_arm_on_its_path_resume_goes_on_and_abort_drops_the_rest() -> None:
    with stepped(idle_config()) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running")
        q = arm.state().q
        d = np.array([0.4, 0.3, -0.4, 0.4, 0.4, 0.4])  # within the joints' limits from the start
        long = arm.move_joints(q + d, duration=3.0)
        assert until(lambda: long.status == "active")
        time.sleep(0.2)
        assert arm.hold() == "ok"
        # At rest (the hold's last creep at 1e-2 rad/s could still cover the 2 mrad below), then standing.
        assert until(lambda: np.abs(arm.state().qd).max() < 2e-3)
        held_at = arm.state().q
        time.sleep(0.5)
        assert np.abs(arm.state().q - held_at).max() < 2e-3 and long.status == "active"
        assert arm.resume() == "ok"
        assert long.wait(60) == "done"
        # An abort mid-move: decelerates, then the active and every queued command end as aborted.
        # The stop is controlled, as run.stop's: the plan's rate falls to 0 within its own peak
        # acceleration (here about 1.8 s of plan time), so the arm stops well before a 6 s move's end.
        first = arm.move_joints(q, duration=6.0)
        queued = arm.move_joints(q + d, duration=1.0)
        assert until(lambda: first.status == "active")
        assert arm.abort() == "ok"
        assert first.wait(5) == "aborted" and queued.wait(5) == "aborted"
        stood = arm.state()
        assert np.abs(stood.qd).max() < 0.05 and np.abs(stood.q - q).max() > 0.05
        # From where it stood, the next command goes on.
        assert arm.move_joints(q, duration=1.5).wait(60) == "done"


def test_teleoperation_refuses_commands_with_its_reason() -> None:
    cfg = idle_config("operator.algorithm=teleoperation", "operator.C_o.kind=joint")
    with stepped(cfg) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.read("op.params")["op_algorithm"] == 1 and arm.read("td.progress")["tick"] >= 0)
        q = arm.state().q
        assert arm.move_joints(q + 0.1, duration=1.0).status.startswith("rejected: teleoperation")


def test_two_clients_setting_at_once_each_get_their_own_answer() -> None:
    """Sets go through each client's slot and one writer of cmd.request: none is lost or answered twice."""
    with stepped(idle_config()) as ns, Arm(ns.gds.name) as a, Arm(ns.gds.name) as b:
        assert until(lambda: a.state().mode == "running")
        answers: dict[str, list[str]] = {"a": [], "b": []}

        def setter(arm: Arm, who: str, key: str, values: list[str]) -> None:
            for v in values:
                answers[who].append(arm.set(key, v))

        ta = threading.Thread(target=setter, args=(a, "a", "td.gains.kp", [str(300 + i) for i in range(8)]))
        tb = threading.Thread(target=setter, args=(b, "b", "sp.wrist.window", [str(2 + i % 3) for i in range(8)]))
        ta.start()
        tb.start()
        ta.join(60)
        tb.join(60)
        assert len(answers["a"]) == len(answers["b"]) == 8
        assert all(x.startswith("ok: td.gains.kp = ") for x in answers["a"]), answers["a"]
        assert all(x.startswith("ok: sp.wrist.window") for x in answers["b"]), answers["b"]
        assert answers["a"][-1].startswith("ok: td.gains.kp = 307")
        # A bad value is refused by its owner with the config's message; a fixed key before forwarding.
        assert a.set("td.gains.kp", -1).startswith("error: td.gains.kp")
        assert a.set("robot", "stanford").startswith("error: robot: cannot change while running")


def test_a_command_flood_is_bounded_by_the_queue_and_the_rate() -> None:
    with stepped(idle_config("l2.queue_depth=3", "l2.max_commands_per_s=20")) as ns, Arm(ns.gds.name) as arm:
        assert until(lambda: arm.state().mode == "running")
        q = arm.state().q
        # Moves long enough that none is done during the flood (the stepped node set runs faster than
        # wall time, and a 1 s move could end between two sends on a busy host: 5 accepted, not 3).
        statuses = [arm.move_joints(q + 0.01 * (i % 2), duration=60.0).status for i in range(20)]
        accepted = statuses.count("accepted")
        refused = [s for s in statuses if s.startswith("rejected:")]
        assert accepted == 3  # accepted and not done: at most the queue's depth
        assert refused and all("queue full" in s or "too fast" in s for s in refused)


# ---- a real run and processes that die --------------------------------------------------------------------
CLIENT_THAT_MOVES = """
import sys, time, numpy as np, nasrem
arm = nasrem.connect(sys.argv[1], name="doomed")
q = arm.state().q
cmd = arm.move_joints(q + 0.2, duration=2.0)
print(cmd.id, cmd.status, flush=True)
time.sleep(120)
"""


def start_idle_run(duration_s: float = 300.0) -> subprocess.Popen:
    """``nasrem run configs/puma_idle.yaml --lockstep`` in a process of its own, its output discarded."""
    return subprocess.Popen(
        [sys.executable, "-m", "nasrem", "run", str(IDLE), "--lockstep", "--duration", str(duration_s),
         "--rerun", "off", "--quiet"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip


def stop_run(run: subprocess.Popen) -> None:
    """Ctrl-C to a ``nasrem run`` process; killed if it has not ended within a minute."""
    run.send_signal(signal.SIGINT)
    try:
        run.wait(60)
    except subprocess.TimeoutExpired:
        run.kill()
        run.wait()


def _segments() -> set[str]:
    return {n for n in os.listdir("/dev/shm") if n.startswith("nasrem_")}


def _of_my_runs(names: set[str]) -> set[str]:
    """The segments among ``names`` of runs this test process started (a segment is named after its
    supervisor's pid: here a ``nasrem run`` child), not of runs another test process has going."""
    mine = set()
    for n in names:
        pid = n[len("nasrem_") :].split("_", 1)[0]
        try:
            with open(f"/proc/{pid}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == os.getpid():
            mine.add(n)
    return mine


def _left_by(run: subprocess.Popen, before: set[str]) -> set[str]:
    """What run ``run`` left in /dev/shm (its pid names its segments)."""
    return {n for n in _segments() - before if n.startswith(f"nasrem_{run.pid}_")}


def connect_when_running(before: set[str], name: str | None = None, timeout_s: float = 90.0) -> Arm:
    """A client of the run started after ``before`` was listed, once its executor runs."""
    from nasrem.client.local import ClientError

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        new = _of_my_runs(_segments() - before)
        if len(new) == 1:
            try:
                arm = Arm(next(iter(new)), name=name)
            except ClientError:
                time.sleep(0.1)
                continue
            if until(lambda a=arm: a.state().mode == "running", 30):
                return arm
            arm.close()
        time.sleep(0.1)
    raise AssertionError("the run did not start")


@contextmanager
def idle_run(*args: str) -> Iterator[set[str]]:
    """``nasrem run configs/puma_idle.yaml ARGS`` in a process of its own, stopped with Ctrl-C at the
    end (exit 0, nothing left in /dev/shm); yields the segments there were before it started."""
    before = _segments()
    run = subprocess.Popen(
        [sys.executable, "-m", "nasrem", "run", str(IDLE), "--duration", "200", "--rerun", "off", "--quiet", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        yield before
        run.send_signal(signal.SIGINT)
        out, _ = run.communicate(timeout=60)
        assert run.returncode == 0, out
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert _left_by(run, before) == set()  # nothing left in /dev/shm


@pytest.mark.slow
def test_a_client_killed_mid_move_leaves_the_run_healthy_and_frees_its_lease(tmp_path: Path) -> None:
    with (
        idle_run("--lockstep", "--summary", str(tmp_path / "summary.json")) as before,
        connect_when_running(before, name="watcher") as watcher,
    ):
        segment = watcher.segment
        start = watcher.state().q
        doomed = subprocess.Popen(
            [sys.executable, "-c", CLIENT_THAT_MOVES, segment], cwd=ROOT, stdout=subprocess.PIPE, text=True
        )
        assert doomed.stdout is not None
        cid, status = doomed.stdout.readline().split()
        assert status in ("accepted", "active")
        doomed.send_signal(signal.SIGKILL)
        doomed.wait()
        # The accepted move goes on to its end and is reported; the lease is freed.
        from nasrem.client.local import Command

        moved = Command(watcher, int(cid), 1, "")
        assert moved.wait(60) == "done"
        assert np.abs(watcher.state().q - (start + 0.2)).max() < 5e-3
        assert until(lambda: watcher.state().lease_holder == "", 10)
        assert watcher.take_lease() == "ok"
        assert watcher.move_joints(start, duration=1.0).wait(60) == "done"


@pytest.mark.slow
def test_the_examples_run_against_a_lockstep_run(tmp_path: Path) -> None:
    before = _segments()
    run = start_idle_run()
    try:
        with connect_when_running(before) as probe:
            segment = probe.segment
        run_id = segment[len("nasrem_") :]
        pick = subprocess.run(
            [sys.executable, "examples/pick_sequence.py", run_id], cwd=ROOT, capture_output=True, text=True, timeout=180
        )
        assert pick.returncode == 0, pick.stdout + pick.stderr
        lines = pick.stdout.strip().splitlines()
        assert len(lines) == 7 and all(" done " in line for line in lines)
        out = tmp_path / "state.csv"
        log = subprocess.run(
            [sys.executable, "examples/state_logger.py", run_id, "--samples", "50", "--out", str(out)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert log.returncode == 0, log.stderr
        rows = out.read_text().strip().splitlines()
        assert rows[0].startswith("tick,q1,") and len(rows) == 51
        ticks = [int(r.split(",")[0]) for r in rows[1:]]
        assert ticks == sorted(ticks) and len(set(ticks)) == 50
    finally:
        stop_run(run)


def test_run_idle_holds_the_start_and_waits_for_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``nasrem run CONFIG --idle``: the demo's start configuration, held, no trajectory of its own."""
    from nasrem.cli import main

    summary = tmp_path / "s.json"
    code = main(
        ["run", str(ROOT / "configs" / "puma.yaml"), "--idle", "--lockstep", "--duration", "1", "--rerun", "off",
         "--quiet", "--summary", str(summary)]
    )  # fmt: skip
    import json

    s = json.loads(summary.read_text())
    assert code == 0 and s["servo_cycles"] == 1001
    assert s["tracking"]["max_joint_error_rad"] < 1e-3 and max(s["tracking"]["peak_joint_speed_rad_s"]) < 0.01
    capsys.readouterr()
    assert main(["run", str(ROOT / "configs" / "puma_force.yaml"), "--idle", "--lockstep", "--duration", "1"]) == 2
    assert "hybrid_force runs a force task" in capsys.readouterr().err


@pytest.mark.slow
def test_a_restarted_executor_rests_where_the_arm_is_and_reports_its_commands_aborted() -> None:
    """SIGKILL to the executor mid-move: the supervisor restarts it; the plan rests at the last set point
    (not back at the configured start), the move is reported aborted, and the next command goes on."""
    before = _segments()
    run = start_idle_run()
    try:
        with connect_when_running(before) as arm:
            start = arm.state().q
            d = np.array([0.4, 0.3, -0.4, 0.4, 0.4, 0.4])
            cmd = arm.move_joints(start + d, duration=4.0)
            assert until(lambda: cmd.status == "active")
            # a quarter of the way (not a wall-clock wait: a lockstep run may finish the move within it)
            assert until(lambda: np.abs(arm.state().q - start).max() > 0.1, 60)
            pid = int(arm.read("stats.executor")["pid"])
            at_kill = arm.state().q
            os.kill(pid, signal.SIGKILL)
            assert cmd.wait(60) == "aborted"
            assert until(lambda: int(arm.read("stats.executor")["pid"]) != pid and arm.state().mode == "running", 60)
            time.sleep(1.0)
            here = arm.state()
            moved = np.abs(at_kill - start).max()
            assert moved > 0.02
            # It rests about where it was (the drives braked while no executor ran), not back at the start.
            assert np.abs(here.q - start).max() > 0.5 * moved
            assert np.abs(here.q - at_kill).max() < 0.5 * moved
            assert np.abs(here.qd).max() < 0.05
            assert arm.move_joints(start, duration=2.0).wait(60) == "done"
    finally:
        stop_run(run)
    assert _left_by(run, before) == set()


@pytest.mark.slow
@pytest.mark.skipif(not futex.FUTEX_WAITV_AVAILABLE, reason="needs futex_waitv")
def test_in_real_time_a_clients_write_wakes_the_command_interface_at_once() -> None:
    # The l2 process runs on a 10 ms grid; a client's write starts its cycle early (wake_on_any),
    # counted in its stats as an early wake-up, instead of waiting for the next grid point.
    with idle_run("--set", "servo.startup_budget=false") as before, connect_when_running(before, "waker") as arm:
        g = GlobalDataSystem.attach_any(arm.segment)
        try:
            stats = g.reader("stats.l2")
            value = stats.new_value()

            def early_wakeups() -> int:
                stats.read(value)
                return int(value["early_wakeups"])

            woken = early_wakeups()
            q = arm.state().q
            for k in range(3):
                assert arm.move_joints(q + 0.02 * ((k + 1) % 2), duration=0.2).wait(60) == "done"
            assert early_wakeups() >= woken + 3, "each command's write woke the interface"
        finally:
            g.close()
