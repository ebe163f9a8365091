"""A writer-to-reader hand-off through the global data system, blocking and spinning, next to a
``multiprocessing.Pipe`` round trip and to a bare Python futex hand-off (the interpreter's floor)."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from nasrem.bench.machine import _pct, _spread
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.runtime.rt import CpuLatencyRequest


# -- GDS vs Pipe -----------------------------------------------------------------------------------
def _spin_reader_main(name: str, n: int, conn: Any) -> None:
    """Reader that busy-polls the record's sequence number (no futex), for the spinning hand-off."""
    from nasrem.gds.bench import bench_layout

    gds = GlobalDataSystem.attach(name, bench_layout(), "bench_reader")
    r = gds.reader("bench.data")
    out = r.new_value()
    lat = np.empty(n, dtype=np.int64)
    conn.send("ready")
    seq = r.seq()
    deadline = time.monotonic() + 60.0
    for i in range(n):
        while r.seq() <= seq or r.seq() & 1:
            if time.monotonic() > deadline:
                lat[i:] = -1
                conn.send(lat)
                gds.close()
                return
        meta = r.read(out)
        lat[i] = time.monotonic_ns() - meta.t_ns
        seq = meta.seq
    conn.send(lat)
    conn.close()
    gds.close()


def bench_spinning_handoff(n: int) -> dict[str, float]:
    """One-way hand-off to a reader that spins on the record instead of blocking in the kernel [µs].

    What the hand-off costs without a scheduler wake-up (the price: a core busy while waiting).
    """
    import random

    from nasrem.gds.bench import bench_layout, reader_process

    rng = random.Random(4)
    with GlobalDataSystem.create(bench_layout(), process="bench_writer") as gds:
        w = gds.writer("bench.data")
        with reader_process(_spin_reader_main, gds.name, n) as parent:
            for i in range(n):
                time.sleep(rng.uniform(2e-4, 5e-4))
                w.publish(i, Status.OK)
            lat = np.asarray(parent.recv(), dtype=float) / 1e3
    lat = lat[lat >= 0]
    return {"p50_us": round(_pct(lat, 50), 2), "p99_us": round(_pct(lat, 99), 2), "samples": int(lat.size)}


def _gds_vs_pipe(n: int) -> dict[str, float]:
    """One repeat: ``n`` GDS hand-offs alternated with ``n`` bare Python futex ones between the same
    two processes, then ``n`` Pipe round trips of the same payload [µs]."""
    from nasrem.gds.bench import bench_paired_handoffs, bench_pipe

    pair = bench_paired_handoffs(n)
    p = bench_pipe(n)
    g = pair["gds_handoff_ns"]
    return {
        "python_futex_handoff_us_p50": pair["python_futex_handoff_ns"]["p50"] / 1e3,
        "ratio_vs_python_futex": pair["ratio"],
        "pair_ratio_p50": pair["pair_ratio_p50"],
        "gds_handoff_us_p50": g["p50"] / 1e3,
        "gds_handoff_us_p99": g["p99"] / 1e3,
        "gds_rtt_us_p50": pair["gds_rtt_ns"]["p50"] / 1e3,
        "pipe_rtt_us_p50": p["pipe_rtt_ns"]["p50"] / 1e3,
        "pipe_handoff_us_p50": p["pipe_handoff_ns"]["p50"] / 1e3,
        "ratio": g["p50"] / p["pipe_rtt_ns"]["p50"],
    }


def bench_gds(n: int, repeats: int) -> dict[str, Any]:
    """GDS hand-off (one way, to a blocked reader) vs ``multiprocessing.Pipe`` round trip, repeated."""
    from nasrem.gds.bench import bench_write_read

    runs = []
    # Under the same PM-QoS request as a run holds (servo.cpu_dma_latency_us = 0): both the futex
    # hand-off and the Pipe wake a blocked process, and a halted vCPU makes either slower alike.
    latency = CpuLatencyRequest(0)
    with latency:
        held = latency.held
        for _ in range(repeats):
            runs.append(_gds_vs_pipe(n))
        spin = bench_spinning_handoff(n)  # under the same request as the round trip it is set against
    wr = bench_write_read(5000)
    return {
        "gds_handoff_spinning_reader_us": spin,
        "ratio_spinning_reader": round(spin["p50_us"] / statistics.median([r["pipe_rtt_us_p50"] for r in runs]), 4),
        "samples_per_repeat": n,
        "cpu_dma_latency_held": held,
        "runs": [{k: round(v, 3) for k, v in r.items()} for r in runs],
        "ratio": _spread([r["ratio"] for r in runs]),
        "ratio_vs_python_futex": _spread([r["ratio_vs_python_futex"] for r in runs]),
        "python_futex_handoff_us_p50": _spread([r["python_futex_handoff_us_p50"] for r in runs]),
        "gds_handoff_us_p50": _spread([r["gds_handoff_us_p50"] for r in runs]),
        "pipe_rtt_us_p50": _spread([r["pipe_rtt_us_p50"] for r in runs]),
        "record_write_us_p50": round(wr["write_ns"]["p50"] / 1e3, 3),
        "record_read_us_p50": round(wr["read_ns"]["p50"] / 1e3, 3),
    }
