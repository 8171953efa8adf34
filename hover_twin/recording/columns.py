"""Arrow columns for a recording, built straight from numpy buffers without intermediate copies.

A batch of rows goes to Rerun as one Arrow record batch holding every per-period entity (one
shared ``sim_time`` column, one list column per component, each tagged with its entity path and
component descriptor), which :meth:`rerun.chunk.Chunk.from_record_batch` splits into one chunk per
entity in a single native call, sent with one ``rr.send_chunks``: the same chunks as one
``send_columns`` per entity, with one call instead of twenty and without rerun's per-column Python
wrappers. The arrays have exactly the Arrow types ``rr.Scalars.columns`` /
``rr.Transform3D.columns`` etc. build (``list<double>``, ``list<fixed_size_list<float not null>[d]>``)
and the same field metadata, so the recording holds the same data either way.

pyarrow wraps numpy memory without a copy and Rerun encodes a chunk later, on its own thread: an
array handed over must never change afterwards. Every buffer handed over is therefore a fresh
allocation of the batch (see :func:`owned`), never a view of the run's table.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.chunk import Chunk

from .layout import TIMELINE

F32_ITEM = pa.field("item", pa.float32(), nullable=False)
SCALARS = "Scalars:scalars"
TRANSLATION = "Transform3D:translation"
QUATERNION = "Transform3D:quaternion"
VECTORS = "Arrows3D:vectors"
_DURATION = pa.duration("ns")
_LIST_F64 = pa.list_(pa.float64())


@lru_cache(maxsize=None)
def descriptor(component: str) -> rr.ComponentDescriptor:
    """The full descriptor (archetype, component type) of e.g. ``"Transform3D:quaternion"``."""
    samples = {
        "Transform3D": lambda: rr.Transform3D.columns(translation=[[0.0, 0.0, 0.0]], quaternion=[[0.0, 0.0, 0.0, 1.0]]),
        "Arrows3D": lambda: rr.Arrows3D.columns(vectors=[[0.0, 0.0, 1.0]]),
        "Scalars": lambda: rr.Scalars.columns(scalars=[0.0]),
    }
    for column in samples[component.split(":")[0]]():
        if column.component_descriptor().component == component:
            return column.component_descriptor()
    raise KeyError(component)


@lru_cache(maxsize=None)
def _fixed_type(d: int) -> pa.DataType:
    return pa.list_(F32_ITEM, d)


@lru_cache(maxsize=None)
def vector_type(d: int) -> pa.DataType:
    """``list<fixed_size_list<float not null>[d]>``: a column of rows of float32 d-vectors."""
    return pa.list_(_fixed_type(d))


def component_type(component: str) -> pa.DataType:
    return {SCALARS: _LIST_F64, TRANSLATION: vector_type(3), QUATERNION: vector_type(4), VECTORS: vector_type(3)}[component]


def time_ns(seconds) -> np.ndarray:
    """Seconds as whole nanoseconds (int64), rounded (Rerun would truncate floats: 2.05 s would
    become 2.049999999 s)."""
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64)


def time_column(seconds) -> rr.TimeColumn:
    """``sim_time`` for times in seconds, rounded to whole nanoseconds (for ``send_columns``)."""
    return rr.TimeColumn(TIMELINE, duration=time_ns(seconds).astype("timedelta64[ns]"))


def duration_array(ns: np.ndarray) -> pa.Array:
    """A ``duration[ns]`` array over int64 nanoseconds, without a copy."""
    ns = owned(ns, np.int64)
    return pa.Array.from_buffers(_DURATION, len(ns), [None, pa.py_buffer(ns)])


@lru_cache(maxsize=64)
def _offsets(rows: int, per_row: int) -> pa.Buffer:
    return pa.py_buffer(np.arange(0, rows * per_row + 1, per_row, dtype=np.int32))


def owned(values, dtype) -> np.ndarray:
    """A C-contiguous array of ``dtype`` that nothing else writes to (a copy unless it already is
    a contiguous array of its own; the caller must not write to it afterwards)."""
    a = np.asarray(values)
    if a.dtype != dtype or not a.flags.c_contiguous or not a.flags.owndata:
        a = np.array(a, dtype=dtype, order="C", copy=True)
    return a


def scalar_array(values: np.ndarray, rows: int) -> pa.Array:
    """``rows`` rows of k float64 scalars (``rr.Scalars.columns`` layout) over a C-contiguous
    float64 array of rows * k values, without a copy (the caller hands ``values`` over)."""
    flat = values.reshape(-1)
    k = flat.size // rows if rows else 1
    child = pa.Array.from_buffers(pa.float64(), flat.size, [None, pa.py_buffer(flat)])
    return pa.Array.from_buffers(_LIST_F64, rows, [None, _offsets(rows, k)], children=[child])


def vector_array(values: np.ndarray, rows: int, per_row: int = 1) -> pa.Array:
    """``rows`` rows of ``per_row`` float32 d-vectors over a C-contiguous float32 array of
    rows * per_row * d values, without a copy (the caller hands ``values`` over)."""
    d = values.shape[-1]
    flat = values.reshape(-1)
    floats = pa.Array.from_buffers(pa.float32(), flat.size, [None, pa.py_buffer(flat)])
    vectors = pa.Array.from_buffers(_fixed_type(d), flat.size // d, [None], children=[floats])
    return pa.Array.from_buffers(vector_type(d), rows, [None, _offsets(rows, per_row)], children=[vectors])


@lru_cache(maxsize=None)
def _field(entity: str, component: str) -> pa.Field:
    d = descriptor(component)
    metadata = {
        "rerun:kind": "data",
        "rerun:entity_path": entity,
        "rerun:component": d.component,
        "rerun:archetype": d.archetype,
        "rerun:component_type": d.component_type,
    }
    return pa.field(f"{entity}:{component}", component_type(component), metadata=metadata)


_TIME_FIELD = pa.field(TIMELINE, _DURATION, nullable=False, metadata={"rerun:kind": "index", "rerun:index_name": TIMELINE})


@lru_cache(maxsize=16)
def _schema(keys: tuple[tuple[str, str], ...]) -> pa.Schema:
    return pa.schema([_TIME_FIELD] + [_field(entity, component) for entity, component in keys])


class RowBatch:
    """The columns of one batch of rows for many entities on one ``sim_time`` column."""

    __slots__ = ("times", "keys", "arrays")

    def __init__(self, times_ns: np.ndarray):
        self.times = duration_array(times_ns)
        self.keys: list[tuple[str, str]] = []
        self.arrays: list[pa.Array] = [self.times]

    def add(self, entity: str, component: str, array: pa.Array) -> None:
        self.keys.append((entity, component))
        self.arrays.append(array)

    def chunks(self) -> list[Chunk]:
        """One chunk per entity, in the order the entities were added."""
        batch = pa.RecordBatch.from_arrays(self.arrays, schema=_schema(tuple(self.keys)))
        return Chunk.from_record_batch(batch)


def send(rec: rr.RecordingStream, *batches: RowBatch) -> None:
    """Send the chunks of ``batches`` (in order) with one call."""
    chunks = [chunk for batch in batches for chunk in batch.chunks()]
    rr.send_chunks(chunks, recording=rec)
