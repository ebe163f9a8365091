"""Single-process simulations of the node set: deterministic references for the multi-process system.

- :mod:`nasrem.sim.closed_loop`: the whole servo chain (arm → SP → WM → TD → arm) in one loop at the
  servo rate, with the dynamics refreshed on its own slower schedule (:func:`run_closed_loop`).
"""

from nasrem.sim.closed_loop import ClosedLoopResult, run_closed_loop

__all__ = ["ClosedLoopResult", "run_closed_loop"]
