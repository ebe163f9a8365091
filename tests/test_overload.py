"""A starved servo chain (the overload issue): the deterministic reproduction of its divergence.

A run on a loaded machine diverged (joint error 13.6 rad with every status line ``ok``): its processes
missed their cycles. Here the run's real nodes are stepped in this process (lockstep,
:class:`~nasrem.inprocess.InProcessNodeSet`), the arm at every tick and the others left out of a
seeded random 45 % of the ticks, as a starved run leaves them (the arm samples on; the nodes take the
newest sample when they run again). The cause was SP's filter: it applied the gain designed for one
period over a gap of several (``tests/test_sp_reference.py`` has the filter's own checks).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.inprocess import InProcessNodeSet
from nasrem.td.td_node import ServoTaskDecompositionNode

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _lockstep(config: str) -> dict[str, Any]:
    cfg = load_config(CONFIGS / config)
    cfg["clock"] = "lockstep"
    return cfg


def starved_run(cfg: dict[str, Any], starved: tuple[str, ...], p: float, ticks: int, seed: int = 1) -> dict[str, float]:
    """Step ``ticks`` ticks, each node of ``starved`` left out of a tick with probability ``p``; the max
    joint error |θ_d - θ_true| and the executor's saturated cycles."""
    rng = np.random.default_rng(seed)
    with InProcessNodeSet(cfg, "lockstep") as ns:
        names = {s.name for s, _, _ in ns.nodes}
        hw = ns.gds.reader("hw.sensors")
        h = hw.new_value()
        ex = next(n for s, n, _ in ns.nodes if s.name == "executor")
        assert isinstance(ex, ServoTaskDecompositionNode)
        worst = 0.0
        for k in range(ticks):
            skip = {n for n in starved if rng.random() < p}
            ns.step(k, only=names - skip)
            hw.read(h)
            worst = max(worst, float(np.abs(ex.inputs.q_d - h["q_true"]).max()))
        return {"max_error_rad": worst, "saturated": ex.executor.saturation_cycles}


@pytest.mark.parametrize(
    "starved",
    [("sp",), ("executor",), ("sp", "executor", "kinematics", "dynamics")],
    ids=["sp", "executor", "every-node"],
)
def test_a_starved_chain_stays_on_its_path(starved: tuple[str, ...]) -> None:
    """configs/puma.yaml's first 2 s (the arm at up to 1.7 rad/s), 45 % of the cycles of the starved
    nodes missed: max joint error below 0.03 rad (measured 10-17 mrad; it was 2-5 rad when SP starved,
    with 250 saturated cycles in the first 0.5 s), no saturated demand."""
    result = starved_run(_lockstep("puma.yaml"), starved, 0.45, 2000)
    assert result["max_error_rad"] < 0.03 and result["saturated"] == 0, result
