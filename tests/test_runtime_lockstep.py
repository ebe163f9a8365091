"""Lockstep: two runs of a 4-process chain (one node at a slower period) are bit-identical."""

from __future__ import annotations

import os

import numpy as np
import pytest

from nasrem.runtime import Supervisor
from nasrem.runtime.testing import chain_layout, chain_specs

TICKS = 1500


def run_chain(slow_period_ticks: int = 4, release_on_publish: bool = False) -> dict[str, np.ndarray]:
    sup = Supervisor(
        chain_layout(history_capacity=TICKS),
        chain_specs(slow_period_ticks=slow_period_ticks, release_on_publish=release_on_publish),
        clock="lockstep",
        max_ticks=TICKS,
        log=None,
    )
    try:
        code = sup.run(duration_s=60.0)
        assert code == 0, sup.reason
        assert sup.reason is not None and "finished" in sup.reason
        out: dict[str, np.ndarray] = {}
        rr = sup.gds.ring_reader("src.history", start="oldest")
        buf = rr.new_buffer(TICKS)
        n, lost = rr.read_new(buf)
        assert (n, lost) == (TICKS, 0)
        out["history"] = buf.copy()
        for rec in ("src.state", "filt.out", "slow.out", "ctl.cmd"):
            r = sup.gds.reader(rec)
            v = r.new_value()
            meta = r.read(v)
            out[rec] = v.copy()
            out[rec + ".cycle"] = np.array(meta.cycle)
        for name in sup.node_names:
            r = sup.gds.reader(f"stats.{name}")
            v = r.new_value()
            r.read(v)
            out[f"cycles.{name}"] = np.array(int(v["cycles"]))
        name = sup.gds.name
    finally:
        sup.close()
    assert not os.path.exists(f"/dev/shm/{name}")
    return out


@pytest.mark.slow
def test_two_lockstep_runs_are_bit_identical() -> None:
    a = run_chain()
    b = run_chain()
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), f"{key} differs between runs"
    hist = a["history"]
    np.testing.assert_array_equal(hist["tick"], np.arange(TICKS))
    assert np.all(hist["u"][0] == 0.0), "tick 0 uses the (zero) command of tick -1"
    assert np.any(hist["u"][10:] != 0.0), "the loop is closed: later ticks use real commands"
    assert int(a["cycles.slow"]) == len(range(1, TICKS, 4))
    assert int(a["slow.out.cycle"]) == 1497 and int(a["ctl.cmd.cycle"]) == TICKS - 1
    # A different slow period changes the outputs: the comparison above is not vacuous.
    c = run_chain(slow_period_ticks=5)
    assert c["history"].tobytes() != hist.tobytes()


@pytest.mark.slow
def test_readers_started_on_a_released_record_compute_the_same_run() -> None:
    # Each stage starts on its upstream record's publication instead of the upstream's end of cycle
    # (futex_waitv where the kernel has it): the same values, tick by tick, as the completion-only run.
    a = run_chain()
    b = run_chain(release_on_publish=True)
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), f"{key} differs with early release"


@pytest.mark.slow
def test_a_released_record_published_twice_in_a_cycle_fails_the_node() -> None:
    # Its readers start on the first publish; a second one in the same cycle would race with them.
    from nasrem.gds import Layout, RecordSpec
    from nasrem.runtime import NodeSpec, RestartPolicy, Schedule
    from nasrem.runtime.ports import Ports
    from nasrem.runtime.testing import VEC

    spec = NodeSpec(
        "twice",
        "nasrem.runtime.testing:TickCounter",
        {"record": "twice.tick", "publishes": 2},
        Schedule(1_000_000),
        RestartPolicy(max_restarts=0),
        ports=Ports(outputs=["twice.tick"], release_on_publish=["twice.tick"]),
    )
    sup = Supervisor(
        Layout(records=[RecordSpec("twice.tick", VEC, "twice")]), [spec], clock="lockstep", max_ticks=50, log=None
    )
    try:
        assert sup.run(duration_s=60.0) == 1
        r = sup.gds.reader("stats.twice")
        v = r.new_value()
        r.read(v)
        assert "twice.tick published 2 times in the cycle of tick 0" in v["error"].item().decode()
    finally:
        sup.close()
