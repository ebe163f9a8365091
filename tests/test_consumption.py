"""Which input versions a node consumed (nasrem.runtime.consumption): the readers keep what they last
copied, and the log holds, per cycle, the newest version of each declared input any of them copied."""

from __future__ import annotations

import numpy as np

from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.layout import Layout, RecordSpec
from nasrem.runtime.consumption import ConsumptionLog, consumed_dtype, ring_name, ring_specs
from nasrem.runtime.ports import Ports
from nasrem.runtime.schedule import Input

VALUE = np.dtype([("x", "<f8")])


def test_the_log_holds_the_newest_version_each_cycle_consumed_of_each_input() -> None:
    ports = Ports(inputs=[Input("a.state", 0), Input("b.terms", 1), Input("a.state", 1)], outputs=["c.out"])
    rings = ring_specs({"c": ports, "idle": Ports(outputs=["d.out"])})
    assert [r.name for r in rings] == [ring_name("c")]  # a node without inputs logs nothing
    assert rings[0].dtype == consumed_dtype(["a.state", "b.terms"])  # each input once, in order
    layout = Layout(
        records=[RecordSpec("a.state", VALUE, "a"), RecordSpec("b.terms", VALUE, "b"), RecordSpec("c.out", VALUE, "c")],
        rings=rings,
    )
    gds = GlobalDataSystem.create(layout)
    try:
        producer = GlobalDataSystem.attach(gds.name, layout, "a")
        consumer = GlobalDataSystem.attach(gds.name, layout, "c")
        w = producer.writer("a.state")
        first, second = consumer.reader("a.state"), consumer.reader("a.state")  # e.g. a LatestValue and a peek
        b = consumer.reader("b.terms")
        log = ConsumptionLog(ports, {"a.state": [first, second], "b.terms": [b]}, consumer.ring_writer(ring_name("c")))
        out = gds.ring_reader(ring_name("c"), start="oldest")
        value = first.new_value()

        log.after_cycle(0)  # nothing read yet: 0 and -1
        w.publish(5)
        first.read(value)
        w.publish(6)
        log.after_cycle(6)  # read once (version of tick 5); a newer one published but not read
        second.read(value)
        log.after_cycle(7)  # the other reader copied the tick-6 version: the newest consumed
        first.read(value)
        b.read(b.new_value())  # never published: not a consumed version
        log.after_cycle(8)

        buf = out.new_buffer(8)
        n, lost = out.read_new(buf)
        assert n == 4 and lost == 0
        rows = buf[:n]
        assert rows["tick"].tolist() == [0, 6, 7, 8]
        assert rows["a.state.tick"].tolist() == [-1, 5, 6, 6]
        seq5, seq6 = int(rows["a.state.seq"][1]), int(rows["a.state.seq"][2])
        assert rows["a.state.seq"][0] == 0 and 0 < seq5 < seq6 == int(rows["a.state.seq"][3])
        assert rows["b.terms.seq"].tolist() == [0] * 4 and rows["b.terms.tick"].tolist() == [-1] * 4
        for handle in (producer, consumer):
            handle.close()
    finally:
        gds.close()


def test_the_replays_version_store_forgets_old_versions_but_each_records_newest() -> None:
    from nasrem.run.as_consumed import VersionStore

    store = VersionStore()
    try:
        for tick in (-1, 0, 5, 10, 15):
            store.keep("a.state", tick, 0, tick, bytes([tick & 0xFF]), seq=2 * (tick + 2))
        store.keep("b.params", -1, 0, 0, b"p", seq=2)  # published once, consumed all run long
        assert store.newest_before("a.state", 12) == (2 * 12, 10)
        assert store.newest_before("a.state", -2) == (0, -1)
        store.prune(before=11)
        assert sorted(t for r, t in store.values if r == "a.state") == [10, 15]  # 10: the newest before 11
        assert ("b.params", -1) in store.values
        assert store.newest_before("a.state", 12) == (24, 10)
    finally:
        store.close()
