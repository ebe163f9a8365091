"""Benchmarks of the global data system next to ``multiprocessing`` pipes and queues, in one run.

:func:`run_all` returns a dict (machine, per-operation costs, hand-off latencies, ratios) that
``scripts/bench_gds.py`` prints as a table and a later ``nasrem bench`` can reuse. Timings on shared
machines are noisy: compare the columns of one run (the ratios), not numbers across runs.

* ``write`` / ``read``: one :meth:`RecordWriter.publish` / :meth:`RecordReader.read` of the payload,
  timed one by one (timer overhead subtracted).
* ``gds handoff``: publish in this process -> a reader *blocked* in ``wait_newer`` in another process
  has woken and copied the value (one way, CLOCK_MONOTONIC is shared by all processes).
* ``gds round trip``: publish -> the other process reads and publishes an ack -> this process sees it.
* ``pipe round trip``: ``Connection.send_bytes`` of the same payload, echoed back.
* ``pipe handoff`` / ``queue handoff``: one way, sender timestamp inside the payload.
* ``python futex handoff``: the same wake-up with nothing of the GDS around it (a shared word, a
  store, ``FUTEX_WAKE``; on the other side ``FUTEX_WAIT`` and a load, through the same ``ctypes``
  calls): the interpreter's floor for a blocking hand-off, which the GDS's is held against.
  :func:`bench_paired_handoffs` takes the two alternately between the same two processes, so their
  ratio does not move with the host between two separate runs.

Each hand-off sample is taken with the receiver idle and blocked (the sender pauses 0.2-0.5 ms
between samples), which is the situation of a node waiting for its upstream.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import platform
import random
import struct
import time
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.layout import Layout, RecordSpec
from nasrem.gds.status import Status

#: The benchmark payload: a 7-joint servo sample (about the size of the project's real records).
PAYLOAD_DTYPE = np.dtype(
    [
        ("stamp_ns", "<i8"),
        ("q", "<f8", (7,)),
        ("qd", "<f8", (7,)),
        ("tau", "<f8", (7,)),
        ("wrench", "<f8", (6,)),
        ("valid", "<u1", (8,)),
    ]
)
_WRITER = "bench_writer"
_READER = "bench_reader"


def bench_layout() -> Layout:
    """Two records: the data (written here) and the ack (written by the other process)."""
    return Layout(
        records=[
            RecordSpec("bench.data", PAYLOAD_DTYPE, _WRITER, "benchmark payload"),
            RecordSpec("bench.ack", PAYLOAD_DTYPE, _READER, "benchmark acknowledgement"),
        ]
    )


def machine_info() -> dict[str, Any]:
    """Where the numbers were measured."""
    model = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)),
        "machine": platform.machine(),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "load_avg_1m": os.getloadavg()[0],
    }


def _summary_ns(samples: np.ndarray) -> dict[str, float]:
    s = np.asarray(samples, dtype=np.float64)
    return {
        "n": int(s.size),
        "p50": float(np.percentile(s, 50)),
        "p99": float(np.percentile(s, 99)),
        "mean": float(s.mean()),
        "max": float(s.max()),
    }


def _timer_overhead_ns(n: int = 2000) -> float:
    mono = time.monotonic_ns
    d = np.empty(n, dtype=np.int64)
    for i in range(n):
        t0 = mono()
        d[i] = mono() - t0
    return float(np.median(d))


def bench_write_read(n: int = 20_000) -> dict[str, dict[str, float]]:
    """Cost of one publish and one read of :data:`PAYLOAD_DTYPE` [ns], in this process."""
    layout = bench_layout()
    mono = time.monotonic_ns
    with GlobalDataSystem.create(layout, process=_WRITER) as gds:
        w = gds.writer("bench.data")
        r = gds.reader("bench.data")
        out = r.new_value()
        over = _timer_overhead_ns()
        wt = np.empty(n, dtype=np.int64)
        rt = np.empty(n, dtype=np.int64)
        for i in range(1000):
            w.publish(i, Status.OK, i)
            r.read(out)
        for i in range(n):
            t0 = mono()
            w.publish(i, Status.OK, t0)
            t1 = mono()
            r.read(out)
            t2 = mono()
            wt[i] = t1 - t0
            rt[i] = t2 - t1
    return {
        "write_ns": _summary_ns(np.maximum(wt - over, 0)),
        "read_ns": _summary_ns(np.maximum(rt - over, 0)),
        "timer_overhead_ns": {"n": 1, "p50": over, "p99": over, "mean": over, "max": over},
    }


@contextlib.contextmanager
def reader_process(target: Callable[..., None], *args: Any) -> Iterator[Connection]:
    """A benchmark's other process (spawned, ``target(*args, conn)``), once it has said it is ready;
    yields this side's end of the pipe, and joins it (killed if it hangs) at the end."""
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    p = ctx.Process(target=target, args=(*args, child), daemon=True)
    p.start()
    try:
        if not parent.poll(60.0):
            raise TimeoutError("benchmark reader did not start")
        parent.recv()
        time.sleep(0.05)
        yield parent
    finally:
        p.join(10.0)
        if p.is_alive():
            p.kill()


def _gds_receiver(name: str) -> tuple[GlobalDataSystem, Callable[[], int]]:
    """The reader's side of a GDS hand-off, attached to segment ``name``: the segment, and a function
    that blocks for the next publish, copies it, acknowledges it and returns its latency from the
    record's write time to the copy done [ns]."""
    gds = GlobalDataSystem.attach(name, bench_layout(), _READER)
    r = gds.reader("bench.data")
    ack = gds.writer("bench.ack")
    out = r.new_value()
    stamp = ack.value["stamp_ns"]
    seq = r.seq()

    def receive() -> int:
        nonlocal seq
        seq = r.wait_newer(seq, 5.0)
        meta = r.read(out)
        t = time.monotonic_ns()
        stamp[...] = t
        ack.publish(meta.cycle, Status.OK, t)
        seq = meta.seq
        return t - meta.t_ns

    return gds, receive


def _gds_reader_main(name: str, n: int, conn: Connection) -> None:
    gds, receive = _gds_receiver(name)
    lat = np.empty(n, dtype=np.int64)
    conn.send("ready")
    for i in range(n):
        lat[i] = receive()
    conn.send(lat)
    conn.close()
    gds.close()


def bench_gds_handoff(n: int = 1000) -> dict[str, dict[str, float]]:
    """One-way hand-off and round trip through the GDS to another process [ns]."""
    layout = bench_layout()
    rng = random.Random(1)
    with GlobalDataSystem.create(layout, process=_WRITER) as gds:
        w = gds.writer("bench.data")
        stamp = w.value["stamp_ns"]  # a field view made once, as nodes make them (nasrem.gds.views)
        ack = gds.reader("bench.ack")
        with reader_process(_gds_reader_main, gds.name, n) as parent:
            rtt = np.empty(n, dtype=np.int64)
            for i in range(n):
                time.sleep(rng.uniform(2e-4, 5e-4))
                t0 = time.monotonic_ns()
                stamp[...] = t0
                w.publish(i, Status.OK, t0)
                ack.wait_cycle_until(i, t0 + 5_000_000_000)
                rtt[i] = time.monotonic_ns() - t0
            lat = parent.recv()
    return {"gds_handoff_ns": _summary_ns(lat), "gds_rtt_ns": _summary_ns(rtt)}


def _pipe_echo_main(conn: Connection, n: int) -> None:
    lat = np.empty(n, dtype=np.int64)
    conn.send_bytes(b"ready")
    for i in range(n):
        data = conn.recv_bytes()
        lat[i] = time.monotonic_ns() - struct.unpack_from("<q", data)[0]
        conn.send_bytes(data)
    conn.send(lat)
    conn.close()


@contextlib.contextmanager
def _futex_words(name: str | None) -> Iterator[tuple[memoryview, int, str]]:
    """64 bytes of shared memory (``name``: attach; None: create, and unlink at the end) as int64
    words, the address of the first and the memory's name: word 0 the data counter (its low half the
    futex word), 1 the stamp [ns], 2 the answer counter."""
    from multiprocessing import shared_memory

    shm = shared_memory.SharedMemory(name) if name else shared_memory.SharedMemory(create=True, size=64)
    buf = shm.buf
    assert buf is not None
    q = buf.cast("q")
    anchor = ctypes.c_char.from_buffer(buf)
    try:
        if name is None:
            q[0] = q[1] = q[2] = 0
        yield q, ctypes.addressof(anchor), shm.name
    finally:
        del anchor
        q.release()
        buf.release()
        shm.close()
        if name is None:
            shm.unlink()


def _bare_receiver(q: memoryview, base: int) -> Callable[[], int]:
    """The reader's side of a bare futex hand-off on the words of :func:`_futex_words`: a function
    that blocks until the counter moves, answers on word 2 and returns the latency from the writer's
    stamp [ns]."""
    from nasrem.gds import futex

    ts = futex.Timespec()
    last = 0

    def receive() -> int:
        nonlocal last
        deadline = time.monotonic_ns() + 5_000_000_000
        while q[0] == last and time.monotonic_ns() < deadline:
            futex.wait_until(base, last, deadline, ts)
        lat = time.monotonic_ns() - q[1]
        last = q[0]
        q[2] = last
        futex.wake_all(base + 16)
        return lat

    return receive


def _bare_sender(q: memoryview, base: int) -> Callable[[int], int]:
    """The writer's side of :func:`_bare_receiver`: ``send(i)`` stores the stamp and counter ``i``
    (> the last), wakes the reader and waits for its answer; returns the round trip [ns]."""
    from nasrem.gds import futex

    ts = futex.Timespec()

    def send(i: int) -> int:
        t0 = time.monotonic_ns()
        q[1] = t0
        q[0] = i
        futex.wake_all(base)
        deadline = t0 + 5_000_000_000
        while q[2] != i and time.monotonic_ns() < deadline:
            futex.wait_until(base + 16, q[2], deadline, ts)
        return time.monotonic_ns() - t0

    return send


def _python_futex_reader_main(shm_name: str, n: int, conn: Connection) -> None:
    lat = np.empty(n, dtype=np.int64)
    with _futex_words(shm_name) as (q, base, _):
        receive = _bare_receiver(q, base)
        conn.send("ready")
        for i in range(n):
            lat[i] = receive()
    conn.send(lat)
    conn.close()


def bench_python_futex_handoff(n: int = 1000) -> dict[str, dict[str, float]]:
    """A bare Python futex hand-off to another process [ns]: a counter word and a stamp in shared
    memory, the writer storing both and waking, the reader blocked in ``FUTEX_WAIT`` on the counter;
    the reader answers on a second word, so the writer paces each sample as the GDS bench does."""
    rng = random.Random(3)
    with (
        _futex_words(None) as (q, base, shm_name),
        reader_process(_python_futex_reader_main, shm_name, n) as parent,
    ):
        send = _bare_sender(q, base)
        rtt = np.empty(n, dtype=np.int64)
        for i in range(1, n + 1):
            time.sleep(rng.uniform(2e-4, 5e-4))
            rtt[i - 1] = send(i)
        lat = parent.recv()
    return {"python_futex_handoff_ns": _summary_ns(lat), "python_futex_rtt_ns": _summary_ns(rtt)}


def _paired_reader_main(name: str, shm_name: str, n: int, conn: Connection) -> None:
    """The reader of :func:`bench_paired_handoffs`: a GDS hand-off, then a bare one, ``n`` times."""
    gds, receive = _gds_receiver(name)
    lat = np.empty((n, 2), dtype=np.int64)
    with _futex_words(shm_name) as (q, base, _):
        receive_bare = _bare_receiver(q, base)
        conn.send("ready")
        for i in range(n):
            lat[i, 0] = receive()
            lat[i, 1] = receive_bare()
    conn.send(lat)
    conn.close()
    gds.close()


def bench_paired_handoffs(n: int = 1000) -> dict[str, Any]:
    """The GDS hand-off and the bare Python futex one, alternated between the same two processes [ns].

    Sample i is a GDS hand-off (publish, the reader blocked in ``wait_newer`` wakes and copies the
    value, then acks) followed, after its own pause, by a bare one (a store and ``FUTEX_WAKE`` on a
    word, the reader blocked in ``FUTEX_WAIT`` on it). Taken one after the other, the two see the same
    host: the ratio of their medians moved by 0.08 over six runs in which the hand-offs themselves
    went from 20 to 56 us, where run back to back as separate benchmarks it swung 0.64-1.74.
    ``ratio`` is that ratio of medians, ``pair_ratio_p50`` the median of the samples' own ratios.

    Each hand-off starts with the value ready and ends when the reader has it: the GDS's at
    ``publish`` (its write time stamped into the record's metadata, the payload filled before), the
    bare one at the store of its stamp, which is all its value is.
    """
    rng = random.Random(5)
    with (
        GlobalDataSystem.create(bench_layout(), process=_WRITER) as gds,
        _futex_words(None) as (q, base, shm_name),
    ):
        send_bare = _bare_sender(q, base)
        w = gds.writer("bench.data")
        stamp = w.value["stamp_ns"]
        ack = gds.reader("bench.ack")
        rtt = np.empty((n, 2), dtype=np.int64)
        with reader_process(_paired_reader_main, gds.name, shm_name, n) as parent:
            for i in range(n):
                time.sleep(rng.uniform(2e-4, 5e-4))
                stamp[...] = i  # the value is ready when the hand-off starts, as a node's is
                t0 = time.monotonic_ns()
                w.publish(i, Status.OK, t0)
                ack.wait_cycle_until(i, t0 + 5_000_000_000)
                rtt[i, 0] = time.monotonic_ns() - t0
                time.sleep(rng.uniform(2e-4, 5e-4))
                rtt[i, 1] = send_bare(i + 1)
            lat = parent.recv()
    gds_ns, bare_ns = _summary_ns(lat[:, 0]), _summary_ns(lat[:, 1])
    return {
        "gds_handoff_ns": gds_ns,
        "gds_rtt_ns": _summary_ns(rtt[:, 0]),
        "python_futex_handoff_ns": bare_ns,
        "python_futex_rtt_ns": _summary_ns(rtt[:, 1]),
        "ratio": gds_ns["p50"] / bare_ns["p50"],
        "pair_ratio_p50": float(np.median(lat[:, 0] / np.maximum(lat[:, 1], 1))),
    }


def bench_pipe(n: int = 1000) -> dict[str, dict[str, float]]:
    """``multiprocessing.Pipe``: one way and round trip of the same payload [ns]."""
    ctx = multiprocessing.get_context("spawn")
    payload = bytearray(np.zeros((), dtype=PAYLOAD_DTYPE).tobytes())
    parent, child = ctx.Pipe()
    p = ctx.Process(target=_pipe_echo_main, args=(child, n), daemon=True)
    p.start()
    rng = random.Random(2)
    try:
        parent.recv_bytes()
        rtt = np.empty(n, dtype=np.int64)
        time.sleep(0.05)
        for i in range(n):
            time.sleep(rng.uniform(2e-4, 5e-4))
            t0 = time.monotonic_ns()
            struct.pack_into("<q", payload, 0, t0)
            parent.send_bytes(payload)
            parent.recv_bytes()
            rtt[i] = time.monotonic_ns() - t0
        lat = parent.recv()
    finally:
        p.join(10.0)
        if p.is_alive():
            p.kill()
    return {"pipe_handoff_ns": _summary_ns(lat), "pipe_rtt_ns": _summary_ns(rtt)}


def _queue_main(q: Any, results: Any, n: int) -> None:
    lat = np.empty(n, dtype=np.int64)
    results.put("ready")
    for i in range(n):
        data = q.get()
        lat[i] = time.monotonic_ns() - struct.unpack_from("<q", data)[0]
    results.put(lat)


def bench_queue(n: int = 1000) -> dict[str, dict[str, float]]:
    """``multiprocessing.Queue``: one-way hand-off of the same payload [ns]."""
    ctx = multiprocessing.get_context("spawn")
    payload = bytearray(np.zeros((), dtype=PAYLOAD_DTYPE).tobytes())
    q = ctx.Queue()
    results = ctx.Queue()
    p = ctx.Process(target=_queue_main, args=(q, results, n), daemon=True)
    p.start()
    rng = random.Random(3)
    try:
        results.get(timeout=60.0)
        time.sleep(0.05)
        for _ in range(n):
            time.sleep(rng.uniform(2e-4, 5e-4))
            struct.pack_into("<q", payload, 0, time.monotonic_ns())
            q.put(bytes(payload))
        lat = results.get(timeout=60.0)
    finally:
        p.join(10.0)
        if p.is_alive():
            p.kill()
        q.close()
        results.close()
    return {"queue_handoff_ns": _summary_ns(lat)}


def run_all(n_ops: int = 20_000, n_handoff: int = 1000) -> dict[str, Any]:
    """Every benchmark, in one run; ratios are relative to the GDS hand-off / round trip (p50)."""
    out: dict[str, Any] = {"machine": machine_info(), "payload_bytes": PAYLOAD_DTYPE.itemsize}
    res: dict[str, dict[str, float]] = {}
    res.update(bench_write_read(n_ops))
    res.update(bench_gds_handoff(n_handoff))
    res.update(bench_pipe(n_handoff))
    res.update(bench_queue(n_handoff))
    out["results"] = res
    g1 = res["gds_handoff_ns"]["p50"]
    g2 = res["gds_rtt_ns"]["p50"]
    out["ratios"] = {
        "pipe_handoff / gds_handoff": res["pipe_handoff_ns"]["p50"] / g1,
        "queue_handoff / gds_handoff": res["queue_handoff_ns"]["p50"] / g1,
        "pipe_rtt / gds_rtt": res["pipe_rtt_ns"]["p50"] / g2,
    }
    return out


def format_table(report: dict[str, Any]) -> str:
    """The report as a text table (µs), with the machine it ran on."""
    m = report["machine"]
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores ({m['affinity']} usable), {m['machine']}, "
        f"Linux {m['kernel']}, Python {m['python']}, numpy {m['numpy']}, load {m['load_avg_1m']:.2f}",
        f"payload: {report['payload_bytes']} bytes",
        f"{'measurement':<28}{'n':>8}{'p50 [µs]':>12}{'p99 [µs]':>12}{'mean [µs]':>12}",
    ]
    labels = {
        "write_ns": "gds record write",
        "read_ns": "gds record read",
        "gds_handoff_ns": "gds hand-off (futex wake)",
        "gds_rtt_ns": "gds round trip",
        "pipe_handoff_ns": "Pipe hand-off",
        "pipe_rtt_ns": "Pipe round trip",
        "queue_handoff_ns": "Queue hand-off",
    }
    for key, label in labels.items():
        s = report["results"].get(key)
        if s is None:
            continue
        lines.append(f"{label:<28}{s['n']:>8}{s['p50'] / 1e3:>12.2f}{s['p99'] / 1e3:>12.2f}{s['mean'] / 1e3:>12.2f}")
    lines.append("ratios (p50):")
    for key, value in report["ratios"].items():
        lines.append(f"  {key:<30}{value:>8.2f}x")
    return "\n".join(lines)
