"""FieldCopies: the byte copies a node's cycle makes between fixed arrays give what numpy's copies give."""

from __future__ import annotations

import numpy as np
import pytest

from nasrem.gds.views import FieldCopies, FieldViews

DTYPE = np.dtype([("tick", "<i8"), ("q", "<f8", (6,)), ("valid", "u1", (6,)), ("T", "<f8", (4, 4))])


def test_copies_give_the_sources_values_in_every_field() -> None:
    value = np.zeros((), dtype=DTYPE)
    f = FieldViews(value)
    q, valid, T, tick = np.zeros(6), np.zeros(6, dtype=bool), np.eye(4), np.zeros((), dtype=np.int64)
    copies = FieldCopies([(f.q, q), (f.valid, valid), (f.T, T), (f.tick, tick)])
    rng = np.random.default_rng(0)
    for _ in range(3):  # the same copies, the sources changed in place between them
        q[:] = rng.normal(size=6)
        valid[:] = rng.random(6) > 0.5
        T[:3, :3] = rng.normal(size=(3, 3))
        tick[...] = rng.integers(0, 1 << 40)
        copies.copy()
        expected = np.zeros((), dtype=DTYPE)
        expected["q"], expected["valid"], expected["T"], expected["tick"] = q, valid, T, tick
        assert value.tobytes() == expected.tobytes()
        assert np.array_equal(f.valid.astype(bool), valid)


def test_the_copies_take_special_values_bit_for_bit() -> None:
    dst, src = np.zeros(4), np.array([np.nan, -0.0, np.inf, 5e-324])
    FieldCopies([(dst, src)]).copy()
    assert dst.tobytes() == src.tobytes()


@pytest.mark.parametrize(
    ("dst", "src", "what"),
    [
        (np.zeros(6), np.zeros(7), "not the same bytes"),
        (np.zeros(6), np.zeros(6, dtype=np.float32), "not the same bytes"),
        (np.zeros(6), np.zeros(6, dtype=np.int64), "not the same bytes"),
        (np.zeros(3), np.eye(4)[:3, 3], "contiguous"),
    ],
)
def test_pairs_that_are_not_one_byte_copy_are_refused(dst: np.ndarray, src: np.ndarray, what: str) -> None:
    with pytest.raises(ValueError, match=what):
        FieldCopies([(dst, src)])


def test_a_read_only_destination_is_refused() -> None:
    dst = np.zeros(3)
    dst.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        FieldCopies([(dst, np.ones(3))])
