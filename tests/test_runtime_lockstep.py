"""Lockstep: two runs of a 4-process chain (one node at a slower period) are bit-identical."""

from __future__ import annotations

import os

import numpy as np
import pytest

from nasrem.runtime import Supervisor
from nasrem.runtime.testing import chain_layout, chain_specs

TICKS = 1500


def run_chain(slow_period_ticks: int = 4) -> dict[str, np.ndarray]:
    sup = Supervisor(
        chain_layout(history_capacity=TICKS),
        chain_specs(slow_period_ticks=slow_period_ticks),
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
