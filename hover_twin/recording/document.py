"""A recording that is not a run (identify's and compare's overlays): one .rrd file, written whole."""

from __future__ import annotations

import contextlib
import uuid
from pathlib import Path
from typing import Iterator

import numpy as np
import rerun as rr

from ..files import atomic_path

TIMELINE = "sim_time"


@contextlib.contextmanager
def rrd_document(path: Path, application_id: str, name: str, blueprint, flag: str = "rrd") -> Iterator:
    """A recording stream saving to a temporary name beside ``path``, its footer written and the file
    renamed into place when the block ends; nothing at ``path`` if the block raises."""
    with atomic_path(path, flag) as tmp:
        rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
        rec.save(str(tmp), default_blueprint=blueprint)
        try:
            rec.send_recording_name(name)
            yield rec
        finally:
            rec.disconnect()  # writes the footer: the file is complete before the rename


def send_series(rec, entity: str, time_s: np.ndarray, table: np.ndarray, names, colors) -> None:
    """Scalars of ``table`` (rows at ``time_s``) under ``entity``, styled once (static)."""
    rec.log(entity, rr.SeriesLines(names=list(names), colors=list(colors)), static=True)
    rec.send_columns(
        entity, indexes=[rr.TimeColumn(TIMELINE, duration=time_s)], columns=rr.Scalars.columns(scalars=np.ascontiguousarray(table))
    )
