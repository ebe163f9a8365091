"""Where the figures were measured (CPU, cores, kernel, Python, load) and the statistics of repeats."""

from __future__ import annotations

import contextlib
import math
import platform
import shutil
import statistics
import subprocess
from typing import Any

import numpy as np

# -- helpers ---------------------------------------------------------------------------------------
#: The probe: a bare loop at module level, as ``python -c`` runs it (globals; in a function, with
#: locals, the same loop takes about half as long).
_PROBE = """
t0 = perf_counter_ns()
x = 0
for _ in range(n):
    x += 1
ns = (perf_counter_ns() - t0) / n
"""


def interpreter_probe_ns(iterations: int = 2_000_000, repeats: int = 5) -> float:
    """This host's interpreter speed now: ns per iteration of a bare ``x += 1`` loop (:data:`_PROBE`),
    the fastest of ``repeats`` (the same interpreter has run it 3-8x slower from one hour to the next
    here, so absolute figures are printed beside it)."""
    import time

    code = compile(_PROBE, "<interpreter probe>", "exec")
    best = math.inf
    for _ in range(repeats):
        scope: dict[str, Any] = {"perf_counter_ns": time.perf_counter_ns, "n": iterations}
        exec(code, scope)  # a fixed string: module-level code is what is measured
        best = min(best, float(scope["ns"]))
    return round(best, 2)


def machine_description() -> dict[str, Any]:
    """Where the numbers were measured: CPU, cores, kernel, Python, load, and ``lscpu``'s key lines."""
    from nasrem.gds.bench import machine_info

    m: dict[str, Any] = machine_info()
    m["platform"] = platform.platform()
    lscpu = shutil.which("lscpu")
    if lscpu:
        with contextlib.suppress(OSError, subprocess.SubprocessError):
            out = subprocess.run([lscpu], capture_output=True, text=True, timeout=10).stdout
            keep = ("Model name", "CPU(s)", "Thread(s) per core", "Hypervisor vendor", "L2 cache", "L3 cache")
            m["lscpu"] = {
                k.strip(): v.strip()
                for k, _, v in (line.partition(":") for line in out.splitlines())
                if k.strip() in keep
            }
    return m


def _spread(values: list[float]) -> dict[str, float | list[float]]:
    """Median, min, max and the values of repeated measurements."""
    clean = [float(v) for v in values if v is not None and not math.isnan(v)]
    if not clean:
        return {"median": math.nan, "min": math.nan, "max": math.nan, "values": []}
    return {
        "median": statistics.median(clean),
        "min": min(clean),
        "max": max(clean),
        "values": [round(v, 4) for v in clean],
    }


def _pct(samples: np.ndarray, q: float) -> float:
    return float(np.percentile(samples, q)) if samples.size else math.nan


def _f(x: Any, fmt: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return format(x, fmt) if isinstance(x, int | float) else str(x)
