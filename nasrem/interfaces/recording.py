"""A run's native recording: every servo cycle of the plant's sensor record and the histories, in one
Apache Arrow IPC file (``nasrem run ... --record PATH``), and reading it back (``nasrem replay``).

The file holds one table with one row per servo tick (``tick``, int64), and for each stream the fields
of its record, named ``<stream>.<field>`` (``docs/recording.md`` lists them):

- ``sensors``: ``hw.sensors`` itself, as the arm published it (raw encoder counts, velocities, torques,
  wrist gauges, sensor ids, stamps, the drives' state): what Sensory Processing read;
- ``hw``: ``hist.hw`` (the plant's truth, the applied torque, latency, MuJoCo's contact force);
- ``sp``: ``hist.sp`` (SP's filtered state and wrench);
- ``servo``: ``hist.servo`` (the executor's set point, state, torque, mode, force task, ...);
- ``consumed.<node>``: for each cycle of the node (at its tick), which version of each of its declared
  inputs it consumed: ``<record>.seq`` (the value's sequence number) and ``<record>.tick`` (its producer's
  tick) (:mod:`nasrem.runtime.consumption`; one stream per node that declares inputs);

and ``requests`` (utf8, null on most rows): the ``nasrem set`` requests answered at that tick, a JSON
list of ``{id, key, value, owner, status, message}`` (``owner``: td, wm, op or l2, whose cycle of that
tick applied or refused it), which a replay sends again at the same tick; and ``inputs`` (utf8, null on
most rows): the inputs from outside the node set its consumer took at that tick (``op.device`` by the
operator, ``l2.command`` by the executor, from their change logs ``hist.op_device`` and
``hist.l2_command``), a JSON list of ``{record, bytes}`` (the value's bytes, base64), which a replay
publishes again for the same tick.

Scalars are Arrow columns of their numpy type; an array field is a fixed-size list of its flattened
values, its shape in the field's metadata (``shape``, JSON). A tick a stream has no sample for (a late
real-time process) is null in that stream's columns. The schema's metadata carries the format
(``nasrem-recording``) and its version, the run's configuration (JSON, the start configuration
resolved), the robot, the servo rate, the clock and each stream's numpy dtype, so a recording replays
without its config file; :func:`read_recording` refuses what it cannot read with a clear error.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

from nasrem.errors import NasremError

FORMAT = "nasrem-recording"
VERSION = 1
#: stream name -> the ring it comes from, and the field that gives a sample's tick.
STREAMS = {
    "sensors": ("hist.sensors", "tick"),
    "hw": ("hist.hw", "tick"),
    "sp": ("hist.sp", "tick"),
    "servo": ("hist.servo", "src_tick"),
}
#: The streams of the nodes' consumed inputs: ``consumed.<node>``, from ring ``hist.consumed.<node>``,
#: keyed by the node's cycle tick.
CONSUMED = "consumed."


def stream_key(stream: str) -> str:
    """The field that gives a sample of ``stream`` its tick."""
    return STREAMS[stream][1] if stream in STREAMS else "tick"


class RecordingError(NasremError):
    """A recording that cannot be read or does not fit (the message says what and where)."""

    exit_code = 2

    def __init__(self, path: str | Path, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = str(path)


def _descr(dtype: np.dtype) -> list[list[Any]]:
    """A JSON form of a structured dtype: [name, base type, shape] per field."""
    out = []
    fields: Any = dtype.fields or {}
    for name in dtype.names or ():
        sub = fields[name][0]
        base, shape = (sub.subdtype[0], list(sub.subdtype[1])) if sub.subdtype else (sub, [])
        out.append([name, base.str, shape])
    return out


def _dtype_of(descr: list[list[Any]]) -> np.dtype:
    return np.dtype([(n, np.dtype(t), tuple(s)) if s else (n, np.dtype(t)) for n, t, s in descr])


def _arrow_type(base: np.dtype) -> pa.DataType:
    if base.kind == "S":
        return pa.binary(base.itemsize)
    return pa.from_numpy_dtype(base)


def schema_for(dtypes: dict[str, np.dtype], metadata: dict[str, str]) -> pa.Schema:
    """The table's schema: ``tick``, the requests, and every stream's fields (module docstring)."""
    fields = [
        pa.field("tick", pa.int64(), nullable=False),
        pa.field("requests", pa.utf8()),
        pa.field("inputs", pa.utf8()),
    ]
    for stream, dtype in dtypes.items():
        for name, base, shape in _descr(dtype):
            t = _arrow_type(np.dtype(base))
            size = int(np.prod(shape)) if shape else 0
            typ = pa.list_(t, size) if shape else t
            fields.append(pa.field(f"{stream}.{name}", typ, metadata={"shape": json.dumps(shape)}))
    return pa.schema(fields, metadata=metadata)


class RecordingWriter:
    """Writes the streams' samples into the file as they come, joined by tick (module docstring).

    Samples arrive per stream in tick order (:meth:`add`); a tick's row is written once every stream has
    passed it by ``FLUSH_MARGIN`` ticks (or at :meth:`close`), so a row holds the samples of the same tick
    whichever stream came first, and the answers of the slower nodes of that tick (:meth:`add_request`).
    ``rows`` counts the rows written, ``samples`` each stream's samples.
    """

    FLUSH_MARGIN = 256

    def __init__(self, path: str | Path, dtypes: dict[str, np.dtype], meta: dict[str, Any]) -> None:
        self.path = Path(path)
        self.dtypes = dict(dtypes)
        metadata = {
            "format": FORMAT,
            "version": str(VERSION),
            "streams": json.dumps({s: _descr(d) for s, d in dtypes.items()}),
            **{k: v if isinstance(v, str) else json.dumps(v) for k, v in meta.items()},
        }
        self.schema = schema_for(self.dtypes, metadata)
        try:
            self._sink = pa.OSFile(str(self.path), "wb")
        except OSError as exc:
            raise RecordingError(self.path, f"cannot write the recording: {exc.strerror or exc}") from None
        self._writer = ipc.new_file(self._sink, self.schema)
        self._pending: dict[str, list[np.ndarray]] = {s: [] for s in dtypes}
        self._latest = {s: -1 for s in dtypes}
        self._next = -1  # the first tick not yet written (-1: the arm's sample before the first tick)
        self._requests: dict[int, list[dict[str, Any]]] = {}
        self._inputs: dict[int, list[dict[str, Any]]] = {}
        self.rows = 0
        self.samples = {s: 0 for s in dtypes}
        self.late = 0  # samples that came after their row was written

    def add(self, stream: str, samples: np.ndarray) -> None:
        """A chunk of one stream's samples (tick order)."""
        if len(samples) == 0:
            return
        self._pending[stream].append(samples.copy())
        self.samples[stream] += len(samples)
        self._latest[stream] = int(samples[stream_key(stream)][-1])

    def add_request(self, tick: int, request: dict[str, Any]) -> None:
        """A ``nasrem set`` request answered at ``tick`` (written with that tick's row)."""
        if tick < self._next:  # (too late for its row: the margin was not enough; keep it with the next)
            tick = self._next
        self._requests.setdefault(int(tick), []).append(request)

    def add_input(self, tick: int, event: dict[str, Any]) -> None:
        """An input taken at ``tick`` (``{record, bytes}``, written with that tick's row)."""
        self._inputs.setdefault(max(int(tick), self._next), []).append(event)

    def flush(self, final: bool = False) -> None:
        """Write the rows every stream has passed (all of them when ``final``). The nodes' consumed
        inputs do not hold the rows back (a node that never runs has none); a sample of theirs more
        than ``FLUSH_MARGIN`` ticks late misses its row and is counted in ``late``."""
        if final:  # (a node's last cycle may come after the arm's last sample: its row is written too)
            upto = max(self._latest.values()) + 1
        else:
            upto = min(t for s, t in self._latest.items() if s in STREAMS) + 1 - self.FLUSH_MARGIN
        if upto <= self._next:
            return
        ticks = np.arange(self._next, upto, dtype=np.int64)
        requests = [json.dumps(self._requests.pop(int(t))) if int(t) in self._requests else None for t in ticks]
        inputs = [json.dumps(self._inputs.pop(int(t))) if int(t) in self._inputs else None for t in ticks]
        columns: list[pa.Array] = [
            pa.array(ticks),
            pa.array(requests, type=pa.utf8()),
            pa.array(inputs, type=pa.utf8()),
        ]
        for stream, dtype in self.dtypes.items():
            key = stream_key(stream)
            chunks = self._pending[stream]
            data = np.concatenate(chunks) if chunks else np.zeros(0, dtype=dtype)
            keep = data[key] >= upto
            self._pending[stream] = [data[keep]] if keep.any() else []
            in_rows = ~keep & (data[key] >= self._next)
            self.late += int(np.count_nonzero(~keep & ~in_rows))
            data = data[in_rows]
            rows = np.zeros(len(ticks), dtype=dtype)
            present = np.zeros(len(ticks), dtype=bool)
            idx = data[key] - self._next
            rows[idx] = data
            present[idx] = True
            columns += _columns(rows, present)
        self._writer.write_batch(pa.RecordBatch.from_arrays(columns, schema=self.schema))
        self.rows += len(ticks)
        self._next = upto

    def close(self) -> None:
        self.flush(final=True)
        self._writer.close()
        self._sink.close()


def _columns(rows: np.ndarray, present: np.ndarray) -> list[pa.Array]:
    mask = ~present
    out: list[pa.Array] = []
    for name in rows.dtype.names or ():
        values = rows[name]
        if values.ndim == 1:
            if values.dtype.kind == "S":
                out.append(pa.array(list(values), type=pa.binary(values.dtype.itemsize), mask=mask))
            else:
                out.append(pa.array(values, mask=mask))
        else:
            n = int(np.prod(values.shape[1:]))
            flat = pa.array(np.ascontiguousarray(values).reshape(-1))
            out.append(pa.FixedSizeListArray.from_arrays(flat, n, mask=pa.array(mask)))
    return out


@dataclass
class Recording:
    """A recording read back: its metadata, configuration, and each stream's samples by tick."""

    path: str
    meta: dict[str, Any]
    config: dict[str, Any]
    ticks: np.ndarray  # (rows,) int64
    streams: dict[str, np.ndarray]  # stream -> structured array (rows,), zeros where absent
    present: dict[str, np.ndarray]  # stream -> (rows,) bool
    requests: dict[int, list[dict[str, Any]]]  # tick -> the nasrem set requests answered at it
    inputs: dict[int, list[dict[str, Any]]]  # tick -> the inputs taken at it ({record, bytes})

    @property
    def rows(self) -> int:
        return int(self.ticks.size)


def read_recording(path: str | Path) -> Recording:
    """The recording at ``path``; :class:`RecordingError` for a missing, truncated, corrupted or
    foreign file, or one of a newer format version."""
    p = Path(path)
    if not p.is_file():
        raise RecordingError(p, "a directory, not a recording" if p.is_dir() else "no such recording")
    try:
        with pa.memory_map(str(p), "r") as source:
            reader = ipc.open_file(source)
            schema = reader.schema
            table = reader.read_all()
    except (pa.ArrowInvalid, pa.ArrowIOError, OSError) as exc:
        raise RecordingError(p, f"not a readable recording (truncated or corrupted?): {exc}") from None
    meta = {k.decode(): v.decode() for k, v in (schema.metadata or {}).items()}
    if meta.get("format") != FORMAT:
        raise RecordingError(p, f"not a nasrem recording (format {meta.get('format')!r})")
    version = int(meta.get("version", "0"))
    if version > VERSION:
        raise RecordingError(p, f"format version {version} is newer than this nasrem reads ({VERSION}): upgrade nasrem")
    try:
        config = json.loads(meta["config"])
        descr = json.loads(meta["streams"])
    except (KeyError, json.JSONDecodeError) as exc:
        raise RecordingError(p, f"its metadata is damaged ({exc})") from None
    ticks = table.column("tick").to_numpy()
    requests: dict[int, list[dict[str, Any]]] = {}
    if "requests" in table.column_names:
        for t, text in zip(ticks, table.column("requests").to_pylist(), strict=True):
            if text:
                requests[int(t)] = json.loads(text)
    inputs: dict[int, list[dict[str, Any]]] = {}
    if "inputs" in table.column_names:  # (a recording of before the input logs has none)
        for t, text in zip(ticks, table.column("inputs").to_pylist(), strict=True):
            if text:
                inputs[int(t)] = json.loads(text)
    streams, present = {}, {}
    for stream, fields in descr.items():
        dtype = _dtype_of(fields)
        rows = np.zeros(len(ticks), dtype=dtype)
        mask = None
        for name, _, shape in fields:
            col = table.column(f"{stream}.{name}").combine_chunks()
            if mask is None:
                mask = col.is_valid().to_numpy(zero_copy_only=False)
            if shape:
                # every row's values, nulls' included (a fixed-size list stores them all)
                n = int(np.prod(shape))
                values = col.values.to_numpy(zero_copy_only=False)[col.offset * n : (col.offset + len(col)) * n]
                rows[name] = values.reshape(len(ticks), *shape)
            elif rows[name].dtype.kind == "S":
                rows[name][mask] = np.array(col.drop_null().to_pylist(), dtype=rows[name].dtype)
            else:
                rows[name][mask] = col.drop_null().to_numpy(zero_copy_only=False)
        streams[stream] = rows
        present[stream] = mask if mask is not None else np.zeros(len(ticks), dtype=bool)
    return Recording(str(p), meta, config, ticks, streams, present, requests, inputs)
