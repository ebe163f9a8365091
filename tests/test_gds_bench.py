"""The benchmark functions run and return complete reports (small sample counts; no timing asserts)."""

from __future__ import annotations

import pytest

from nasrem.gds.bench import format_table, run_all
from nasrem.runtime.bench import bench_sleep, format_sleep_table


@pytest.mark.slow
def test_bench_report_is_complete() -> None:
    report = run_all(n_ops=2000, n_handoff=60)
    for key in (
        "write_ns",
        "read_ns",
        "gds_handoff_ns",
        "gds_rtt_ns",
        "pipe_rtt_ns",
        "pipe_handoff_ns",
        "queue_handoff_ns",
    ):
        s = report["results"][key]
        assert s["n"] > 0 and 0 < s["p50"] <= s["p99"] <= s["max"], key
    assert set(report["ratios"]) == {"pipe_handoff / gds_handoff", "queue_handoff / gds_handoff", "pipe_rtt / gds_rtt"}
    assert all(v > 0 for v in report["ratios"].values())
    table = format_table(report)
    assert "gds hand-off" in table and "machine:" in table


def test_sleep_bench_report() -> None:
    rep = bench_sleep(n=100, period_ns=500_000)
    assert set(rep) >= {"clock_nanosleep", "nanosleep+spin", "time.sleep+spin"}
    assert rep["nanosleep+spin"]["p50_us"] >= 0
    assert "nanosleep+spin" in format_sleep_table(rep)


def test_the_bare_python_futex_hand_off_is_measured_and_cleans_up() -> None:
    import os

    from nasrem.gds.bench import bench_python_futex_handoff

    before = set(os.listdir("/dev/shm"))
    rep = bench_python_futex_handoff(40)
    assert rep["python_futex_handoff_ns"]["n"] == 40
    # Every sample is a real wake-up: later than the stamp, and the round trip longer than one way.
    assert 0 < rep["python_futex_handoff_ns"]["p50"] < rep["python_futex_rtt_ns"]["p50"]
    assert set(os.listdir("/dev/shm")) == before


def test_the_paired_hand_offs_alternate_in_one_process_pair_and_clean_up() -> None:
    import os

    from nasrem.gds.bench import bench_paired_handoffs

    before = set(os.listdir("/dev/shm"))
    rep = bench_paired_handoffs(40)
    assert rep["gds_handoff_ns"]["n"] == rep["python_futex_handoff_ns"]["n"] == 40
    # Every sample is a real wake-up: later than its stamp, and each round trip longer than one way.
    for kind in ("gds", "python_futex"):
        assert 0 < rep[f"{kind}_handoff_ns"]["p50"] < rep[f"{kind}_rtt_ns"]["p50"]
    assert rep["ratio"] == rep["gds_handoff_ns"]["p50"] / rep["python_futex_handoff_ns"]["p50"]
    assert rep["pair_ratio_p50"] > 0
    assert set(os.listdir("/dev/shm")) == before
