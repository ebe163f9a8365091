"""Stress: one writer process and three reader processes hammer one record; zero torn reads."""

from __future__ import annotations

import multiprocessing
import time
from multiprocessing.connection import Connection

import numpy as np
import pytest

from nasrem.gds import GlobalDataSystem, Layout, RecordSpec

# ~1.3 KB: big enough that a copy takes many stores, so an unprotected reader would tear.
PAYLOAD = np.dtype([("a", "<f8", (64,)), ("b", "<i8", (64,)), ("c", "<u1", (256,)), ("n", "<i8")])
LAYOUT = Layout(records=[RecordSpec("stress.value", PAYLOAD, "writer")])
DURATION_S = 3.0


def _writer(name: str, start: object, conn: Connection) -> None:
    g = GlobalDataSystem.attach(name, LAYOUT, "writer")
    w = g.writer("stress.value")
    v = w.value
    start.wait(30)  # type: ignore[attr-defined]
    end = time.monotonic() + DURATION_S
    k = 0
    while time.monotonic() < end:
        for _ in range(100):
            k += 1
            v["a"] = k * 1.5
            v["b"] = k
            v["c"] = k & 0xFF
            v["n"] = k
            w.publish(k)
    conn.send(k)
    g.close()


def _reader(name: str, start: object, conn: Connection, unprotected: bool) -> None:
    g = GlobalDataSystem.attach(name, LAYOUT, "reader")
    r = g.reader("stress.value")
    out = r.new_value()
    raw = np.ndarray((), dtype=PAYLOAD, buffer=g._seg.buf, offset=LAYOUT.area("stress.value").payload_offset)
    reads = torn = retries = gave_up = 0
    start.wait(30)  # type: ignore[attr-defined]
    end = time.monotonic() + DURATION_S
    last = 0
    while time.monotonic() < end:
        for _ in range(50):
            if unprotected:
                out[...] = raw  # a plain copy, no seqlock: the control
                cycle = int(out["n"])
            else:
                meta = r.read(out)
                retries += meta.retries
                if not meta.consistent:
                    gave_up += 1
                    continue
                if meta.seq == 0:
                    continue  # nothing published yet
                cycle = meta.cycle
            n = int(out["n"])
            reads += 1
            ok = (
                np.all(out["a"] == n * 1.5)
                and np.all(out["b"] == n)
                and np.all(out["c"] == (n & 0xFF))
                and (unprotected or cycle == n)
                and n >= last
            )
            if not ok:
                torn += 1
            last = n
    del raw
    conn.send({"reads": reads, "torn": torn, "retries": retries, "gave_up": gave_up})
    g.close()


@pytest.mark.slow
def test_no_torn_reads_under_load() -> None:
    ctx = multiprocessing.get_context("spawn")
    with GlobalDataSystem.create(LAYOUT, process="setup") as gds:
        start = ctx.Event()
        pipes = []
        procs = []
        wp, wc = ctx.Pipe()
        procs.append(ctx.Process(target=_writer, args=(gds.name, start, wc)))
        for i in range(4):
            rp, rc = ctx.Pipe()
            pipes.append(rp)
            procs.append(ctx.Process(target=_reader, args=(gds.name, start, rc, i == 3)))
        for p in procs:
            p.start()
        time.sleep(0.5)
        start.set()
        results = [rp.recv() for rp in pipes]
        written = wp.recv()
        for p in procs:
            p.join(20)
            assert p.exitcode == 0
    protected, control = results[:3], results[3]
    summary = ", ".join(f"{r['reads']} reads/{r['retries']} retries/{r['gave_up']} gave up" for r in protected)
    print(
        f"\nstress: {written} publishes; readers: {summary}; torn {sum(r['torn'] for r in protected)}; "
        f"unprotected control reader: {control['torn']} torn of {control['reads']}"
    )
    assert written > 1000
    for r in protected:
        assert r["reads"] > 1000
        assert r["torn"] == 0
