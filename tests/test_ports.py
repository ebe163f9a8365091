"""One contract per node: each node declares what it reads, writes and waits for, and the wiring is
derived from the declarations (the layout's writers, the lockstep plan, the wake-ups); a node that
opens anything it did not declare fails at start-up, naming the record."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

from nasrem.config import load_config
from nasrem.errors import ConfigError, RuntimeFault
from nasrem.interfaces.records import EXTERNAL_WRITERS, build_layout, record_dtypes
from nasrem.nodeset import build_node_layout, build_node_specs, declared_ports, layout_writers, servo_period_ns
from nasrem.runtime.lockstep import LockstepPlan
from nasrem.runtime.ports import Ports, check_watches, record_writers
from nasrem.runtime.schedule import Input, Schedule
from nasrem.runtime.supervisor import Supervisor

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_every_record_has_one_declared_writer_and_the_plan_has_no_deadlock(path: Path) -> None:
    cfg = load_config(path)
    writers = layout_writers(cfg)
    assert set(writers) == set(record_dtypes(cfg["dof"]))
    for record, process in EXTERNAL_WRITERS.items():
        assert writers[record] == process
    specs = build_node_specs(cfg)
    for s in specs:
        assert s.ports is not None
        assert s.schedule.inputs == tuple(s.ports.inputs) and s.schedule.wake_on == tuple(s.ports.wake_on)
    plan = LockstepPlan.build(build_node_layout(cfg), {s.name: s.schedule for s in specs}, servo_period_ns(cfg))
    plan.check()


def test_a_record_declared_by_two_writers_or_by_none_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"'a\.b' is declared by both x and y"):
        record_writers({"x": Ports(outputs=["a.b"]), "y": Ports(outputs=["a.b"])}, {})
    writers = layout_writers(load_config(ROOT / "configs" / "puma.yaml"))
    del writers["wm.avoidance"]
    with pytest.raises(ConfigError, match=r"no process declares writing wm\.avoidance"):
        build_layout(6, writers)


def test_a_writing_node_may_not_watch_what_another_node_writes() -> None:
    cfg = load_config(ROOT / "configs" / "puma.yaml")
    ports = declared_ports(cfg)
    ports["kinematics"] = dataclasses.replace(ports["kinematics"], watches=("td.setpoint",))
    with pytest.raises(ConfigError, match=r"kinematics watches 'td\.setpoint', written by node executor"):
        check_watches(ports, layout_writers(cfg), ["executor", "kinematics"])
    # An observer (it writes nothing) may: the viewer watches every ring.
    check_watches({"viewer": Ports(watches=["hist.servo"])}, {"hist.servo": "executor"}, ["executor"])


def test_an_input_is_not_also_a_watch() -> None:
    with pytest.raises(ConfigError, match=r"sp\.wrist: declared both"):
        Ports(inputs=[Input("sp.wrist", 0)], watches=["sp.wrist"])


@pytest.mark.slow
def test_a_real_node_reading_an_undeclared_record_fails_the_lockstep_run_at_start(tmp_path: Path) -> None:
    """The kinematics support still reads ``sp.wrist`` but its declaration leaves it out: in a
    multi-process lockstep run it fails in configure, the run does not start, and says why."""
    cfg = load_config(ROOT / "configs" / "puma.yaml")
    cfg["clock"] = "lockstep"
    specs = build_node_specs(cfg)
    from nodes_for_tests import KinematicsWithoutTheWrist

    ports = KinematicsWithoutTheWrist.declare(next(s.config for s in specs if s.name == "kinematics"))
    specs = [
        dataclasses.replace(
            s,
            factory="nodes_for_tests:KinematicsWithoutTheWrist",
            ports=ports,
            schedule=Schedule(s.schedule.period_ns, s.schedule.phase_ns, ports.wake_on, ports.inputs),
        )
        if s.name == "kinematics"
        else s
        for s in specs
    ]
    before = {n for n in os.listdir("/dev/shm") if n.startswith(f"nasrem_{os.getpid()}_")}
    sup = Supervisor(build_node_layout(cfg), specs, clock="lockstep", base_period_ns=servo_period_ns(cfg), max_ticks=50)
    with pytest.raises(RuntimeFault, match=r"kinematics.*'sp\.wrist' to read without declaring it"):
        sup.start()
    sup.close()
    after = {n for n in os.listdir("/dev/shm") if n.startswith(f"nasrem_{os.getpid()}_")}
    assert after == before
