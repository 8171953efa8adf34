"""Where a sweep's rows go: nowhere (kept in memory), a file, or a stream.

- A file (``.parquet`` or ``.csv``): every row so far rewritten atomically to ``PATH.part`` after
  every finished batch, ``PATH.part`` renamed onto ``PATH`` at the end (onto a symlink's target:
  the link stays). An interrupted sweep leaves ``PATH.part``; ``resume`` takes its rows (or a
  finished ``PATH``'s) back if the same plan wrote them (``plan_hash``).
- A stream (a FIFO, a character device, ``-``): CSV, the header first, then each batch's rows
  (sorted by run) as it finishes; no ``.part``, no resume.

Writes hold SIGINT and SIGTERM until they are complete, so an interrupt never costs a finished row.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..files import OutputError, Target, WriteFailed, Writer, check_writable
from ..signals import interrupts_deferred
from .rows import csv_bytes, output_format, part_path, read_rows, write_rows
from .vary import Axis


class SweepOutput:
    """A sweep's output target and every row it holds (the resumed ones first). Use :meth:`open`,
    then :meth:`add` per finished batch and :meth:`finish` once."""

    def __init__(self, out: Path | str | None, vary: tuple[Axis, ...], target: Target | None, fmt: str | None):
        self.out = out  # as the outcome reports it: a file's as a Path, a stream's as given
        self.vary = vary
        self.target = target
        self.fmt = fmt  # "parquet" or "csv"; None without an output
        self.done: list[dict] = []  # rows taken back by resume, by run
        self.rows: list[dict] = []  # the resumed rows, then every batch's as it came
        self.stream: Writer | None = None

    @property
    def streamed(self) -> bool:
        return self.target is not None and self.target.streamed

    @classmethod
    def open(
        cls, out: Path | str | None, vary: tuple[Axis, ...] = (), *, resume: bool = False, plan_hash: str = "", planned: int = 0
    ) -> "SweepOutput":
        """Check ``out`` before any run (OutputError: nothing written), take back the rows of an earlier
        run of the same plan (``resume``; runs below ``planned``), and open a stream with its header."""
        if out is None:
            return cls(None, vary, None, None)
        target = check_writable(out, "out")
        if target.streamed:
            if str(out).lower().endswith(".parquet"):
                raise OutputError(f"out: {out} is a pipe or a device: it takes CSV rows, not Parquet", argument="out")
            if resume:
                raise OutputError(f"resume: {out} is a pipe or a device; resume needs a file", argument="resume")
            output = cls(out, vary, target, "csv")
        else:
            output = cls(Path(out), vary, target, output_format(out))
            output.done = output._resumed(plan_hash, planned) if resume else output._refuse_part()
        output.rows = list(output.done)
        if output.streamed:
            output.stream = Writer(target, binary=True)
            output.stream.write(csv_bytes([], vary, header=True))
        return output

    def _refuse_part(self) -> list[dict]:
        part = part_path(self.out)
        if part.exists():
            raise OutputError(f"out: {part} holds an interrupted sweep: resume it or delete it", argument="out")
        return []

    def _resumed(self, plan_hash: str, planned: int) -> list[dict]:
        """The rows of ``PATH.part`` (or a finished ``PATH``) by run; OutputError if another plan wrote them."""
        part = part_path(self.out)
        source = part if part.exists() else (self.out if self.out.exists() else None)
        if source is None:
            return []
        existing = read_rows(source, self.vary)
        foreign = {r["plan_hash"] for r in existing} - {plan_hash}
        if foreign:
            raise OutputError(
                f"resume: {source} was written by a different sweep (config, [sweep], ics, angles, scenarios, controllers or vary differ)",
                argument="resume",
            )
        by_run = {r["run"]: r for r in existing}
        return [by_run[i] for i in sorted(by_run) if i < planned]

    @property
    def done_runs(self) -> set[int]:
        return {r["run"] for r in self.done}

    def add(self, unit_rows: list[dict]) -> None:
        """A finished batch's rows: kept, and written out (WriteFailed if the write fails)."""
        self.rows.extend(unit_rows)
        with interrupts_deferred():
            if self.stream is not None:
                self.stream.write(csv_bytes(unit_rows, self.vary, header=False))
                self.stream.flush()
            elif self.out is not None:
                write_rows(self.rows, part_path(self.out), self.fmt, self.vary)

    def finish(self, *, interrupted: bool, failed: str = "") -> str:
        """After the runs: a stream committed (dropped after a failed write ``failed``); a file's rows
        written to ``PATH.part`` and, unless ``interrupted``, renamed onto ``PATH`` (nothing done after a
        failed write: the last good ``PATH.part`` stands). Returns the write error, ``failed`` or ''."""
        if self.stream is not None:
            with interrupts_deferred():
                if failed:
                    self.stream.abort()
                else:
                    try:
                        self.stream.commit()
                    except WriteFailed as exc:
                        return str(exc)
        elif self.out is not None and not failed:
            part = part_path(self.out)
            try:
                with interrupts_deferred():
                    if self.rows or not interrupted:
                        write_rows(self.rows, part, self.fmt, self.vary)
                    if not interrupted:
                        os.replace(part, self.target.final)  # onto a symlink's target: the link stays
            except WriteFailed as exc:
                return str(exc)
        return failed
