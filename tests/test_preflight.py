"""The start-up checks of a real-time run (nasrem.run.preflight): the timing budget and shared cores.

The budget's refusal is shown with a per-cycle cost injected into the executor's cycle (2 ms of busy
work: more than the 1 kHz budget on any host, so the outcome does not depend on this host's speed);
the shared-cores refusal with segments this test creates as stand-ins for other live runs.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from nasrem.cli import main
from nasrem.config import load_config
from nasrem.errors import ConfigError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.nodeset import build_node_layout
from nasrem.run import preflight
from nasrem.runtime.control import SUPERVISOR_RECORD, RunState, supervisor_record_spec
from nasrem.td.td_node import ServoTaskDecompositionNode

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
INJECTED_S = 0.002


@pytest.fixture
def budget_on(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(preflight.ENV_OFF, raising=False)
    monkeypatch.setattr(preflight, "other_realtime_runs", lambda own=None, settle_s=1.0: [])


@pytest.fixture
def slow_executor(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every executor cycle costs 2 ms more (busy work, as a slow host's would)."""
    cycle = ServoTaskDecompositionNode.cycle

    def slow(self: ServoTaskDecompositionNode, tick: int, t_ns: int) -> None:
        t_end = time.perf_counter() + INJECTED_S
        while time.perf_counter() < t_end:
            pass
        cycle(self, tick, t_ns)

    monkeypatch.setattr(ServoTaskDecompositionNode, "cycle", slow)
    monkeypatch.setattr(preflight, "MEASURE_TICKS", 160)
    monkeypatch.setattr(preflight, "WARMUP_TICKS", 40)


def test_a_chain_that_cannot_fit_the_period_is_refused_before_any_process_starts(
    budget_on: None, slow_executor: None, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["run", str(CONFIGS / "puma.yaml"), "--duration", "1", "--rerun", "off", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "servo.rate_hz: 1000 Hz does not fit this host" in err and "Traceback" not in err
    assert "us per cycle" in err and "The highest rate that fits is" in err
    assert "starting" not in err  # no node process was started


def test_rate_auto_takes_the_highest_rate_that_fits(budget_on: None, slow_executor: None) -> None:
    """With 2 ms more per cycle (a median above 2 ms: at most 200 Hz fits 0.4 of the period), auto takes
    the highest of its rates whose period the median fits half of."""
    cfg = load_config(CONFIGS / "puma.yaml", ["servo.rate_hz=auto"])
    assert cfg["servo"]["rate_hz"] == 1000.0 and cfg["servo_rate_auto"]
    found = preflight.startup_budget(cfg)
    assert found["checked"] and found["auto"] and found["chain_p50_us"] > INJECTED_S * 1e6
    fitting = [r for r in preflight.AUTO_RATES_HZ if found["chain_p50_us"] * 1e-6 <= preflight.BUDGET_FRACTION / r]
    assert cfg["servo"]["rate_hz"] == found["rate_hz"] == fitting[0] <= 200.0


def test_the_budget_is_not_checked_for_lockstep_or_when_off(budget_on: None, slow_executor: None) -> None:
    cfg = load_config(CONFIGS / "puma.yaml")
    cfg["clock"] = "lockstep"
    assert preflight.startup_budget(cfg) == {"checked": False, "why": "lockstep run"}
    cfg = load_config(CONFIGS / "puma.yaml", ["servo.startup_budget=off"])
    assert preflight.startup_budget(cfg)["checked"] is False


def test_a_fast_enough_chain_starts_and_says_what_it_measured(budget_on: None) -> None:
    cfg = load_config(CONFIGS / "puma.yaml", ["servo.rate_hz=100"])  # a 10 ms period: any host fits
    found = preflight.startup_budget(cfg)
    assert found["checked"] and found["rate_hz"] == 100.0 and found["highest_rate_hz"] > 100.0
    assert set(found["nodes_p50_us"]) >= {"arm", "sp", "kinematics", "executor"}  # (at 100 Hz, more)


# ---- shared cores -------------------------------------------------------------------------------------------
@pytest.fixture
def live_runs(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """Make segments standing in for live runs (this process is their creator: alive)."""
    monkeypatch.delenv(preflight.ENV_OFF, raising=False)
    made: list[GlobalDataSystem] = []
    layout = build_node_layout(load_config(CONFIGS / "puma.yaml"), [supervisor_record_spec(["arm"])])

    def make(lockstep: bool, state: RunState = RunState.RUNNING) -> GlobalDataSystem:
        gds = GlobalDataSystem.create(layout, process="supervisor")
        w = gds.writer(SUPERVISOR_RECORD)
        w.value["state"] = state
        w.value["lockstep"] = int(lockstep)
        w.publish(0)
        made.append(gds)
        return gds

    others = {s.name for s in preflight.list_segments()}  # other runs on this machine are not ours
    real = preflight.list_segments
    monkeypatch.setattr(preflight, "list_segments", lambda: [s for s in real() if s.name not in others])
    yield make
    for g in made:
        g.close()


def test_a_real_time_run_refuses_to_start_while_another_is_live_naming_it(live_runs: Any) -> None:
    cfg = load_config(CONFIGS / "puma.yaml")
    lockstep_run = live_runs(lockstep=True)
    preflight.refuse_shared_cores(cfg)  # a lockstep run keeps no deadlines: not counted
    other = live_runs(lockstep=False)
    with pytest.raises(ConfigError) as exc:
        preflight.refuse_shared_cores(cfg)
    assert exc.value.key == "servo.startup_budget" and other.run_id in str(exc.value)
    assert lockstep_run.run_id not in str(exc.value)
    cfg["clock"] = "lockstep"
    preflight.refuse_shared_cores(cfg)  # a lockstep run is never refused
    off = load_config(CONFIGS / "puma.yaml", ["servo.startup_budget=off"])
    preflight.refuse_shared_cores(off)


def test_of_two_runs_started_together_the_one_whose_segment_came_second_refuses(live_runs: Any) -> None:
    cfg = load_config(CONFIGS / "puma.yaml")
    first = live_runs(lockstep=False, state=RunState.STARTING)
    second = live_runs(lockstep=False, state=RunState.STARTING)
    preflight.refuse_shared_cores(cfg, first.name)  # the other one is younger: it refuses, not this one
    with pytest.raises(ConfigError, match=first.run_id):
        preflight.refuse_shared_cores(cfg, second.name)
