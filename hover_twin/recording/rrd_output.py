"""An .rrd output that respects its path and reports its failures.

Rerun's file sink writes wherever it is pointed and, on a failed write, only logs (the file is
then silently truncated, or the sink hangs, holding the GIL, where no signal gets through). So
Rerun writes into a private FIFO, which a thread of ours drains into the real output through
:class:`hover_twin.files.Writer`. A regular file (or a symlink's target) is written through a
temporary name and a rename, the bytes moved by splice(2) in that one thread, as fast as the disk
takes them. A FIFO or a device, which may take nothing for any time, gets the bytes through a
queue that the drain fills at once (Rerun never waits for it) and a second thread that writes; an
output that does not take them (a FIFO nobody reads) holds at most MAX_BACKLOG_BYTES in memory. A
failed write (no space left, an I/O error) is caught there: the rest is drained unwritten, the
temporary file is dropped and :meth:`RrdOutput.close` raises the
:class:`~hover_twin.files.WriteFailed` that names the flag, the path and the OS error.
"""

from __future__ import annotations

import contextlib
import errno
import os
import queue
import shutil
import tempfile
import threading

from ..files import Target, WriteFailed, Writer

CHUNK_BYTES = 1 << 20
PIPE_BYTES = 1 << 20  # a larger FIFO buffer: fewer wake-ups of the drain thread
CLOSE_TIMEOUT_S = 8.0  # after Rerun closes the FIFO, the output has this long to take the rest
MAX_BACKLOG_BYTES = 256 << 20
NO_SPLICE = {errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP}  # splice(2) not offered: read and write


class RrdOutput:
    """Start with the target; hand ``fifo`` to ``rr.FileSink``; :meth:`close` after ``rec.disconnect()``."""

    def __init__(self, target: Target):
        self.target = target
        self.folder = tempfile.mkdtemp(prefix="hover-twin-rrd-")
        self.fifo = os.path.join(self.folder, "relay.rrd")
        os.mkfifo(self.fifo, 0o600)
        self.error: WriteFailed | None = None
        self.bytes = 0
        self._writer: Writer | None = None
        self._chunks: queue.Queue = queue.Queue()
        self._backlog = 0
        # a regular file never blocks for long: one thread moves the bytes into it in the kernel;
        # a stream (a FIFO, a device) may block: the drain queues, a second thread writes
        jobs = [(self._read, "drain"), (self._relay, "writer")] if target.streamed else [(self._copy_to_file, "file")]
        self._threads = [threading.Thread(target=job, name=f"hover-twin rrd {name}", daemon=True) for job, name in jobs]
        for thread in self._threads:
            thread.start()

    def _open_fifo(self):
        source = open(self.fifo, "rb", buffering=0)  # returns once Rerun opens the FIFO
        with contextlib.suppress(OSError, AttributeError):  # Linux only; the default 64 KB works too
            import fcntl

            fcntl.fcntl(source.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        return source

    def _copy_to_file(self) -> None:
        """FIFO -> a regular file's temporary, by splice(2) where it works (no copies through
        Python), by read and write otherwise; after a failed write the rest is drained unread."""
        with self._open_fifo() as source:
            fd = source.fileno()
            try:
                self._writer = Writer(self.target, binary=True)
            except WriteFailed as exc:
                self.error = exc
            spliced = hasattr(os, "splice")
            while self.error is None:
                try:
                    if spliced:
                        try:
                            n = os.splice(fd, self._writer.file.fileno(), CHUNK_BYTES)
                        except OSError as exc:
                            if exc.errno not in NO_SPLICE or self.bytes:
                                raise
                            spliced = False  # a kernel or file system that does not splice
                            continue
                    else:
                        data = os.read(fd, CHUNK_BYTES)
                        self._writer.write(data)
                        n = len(data)
                except (OSError, WriteFailed) as exc:
                    self.error = exc if isinstance(exc, WriteFailed) else self.target.failed(exc)
                    self._writer.abort()
                    break
                if not n:
                    return
                self.bytes += n
            with contextlib.suppress(OSError):  # Rerun must never block on the FIFO
                while os.read(fd, CHUNK_BYTES):
                    pass

    def _read(self) -> None:
        with self._open_fifo() as source:
            while True:
                data = source.read(CHUNK_BYTES)
                if not data:
                    break
                if self.error is None:
                    self._backlog += len(data)
                    if self._backlog > MAX_BACKLOG_BYTES:
                        self.error = self.target.failed(BlockingIOError(f"the output takes no data ({MAX_BACKLOG_BYTES >> 20} MB waiting)"))
                    else:
                        self._chunks.put(data)
        self._chunks.put(None)

    def _relay(self) -> None:
        try:
            self._writer = Writer(self.target, binary=True)  # may wait for a FIFO's reader
        except WriteFailed as exc:
            self.error = exc
        while True:
            data = self._chunks.get()
            if data is None:
                return
            self._backlog -= len(data)
            if self.error is None:
                try:
                    self._writer.write(data)
                    self.bytes += len(data)
                except (WriteFailed, BrokenPipeError) as exc:
                    self.error = exc if isinstance(exc, WriteFailed) else self.target.failed(exc)
                    self._writer.abort()

    def close(self, keep: bool = True) -> None:
        """Wait for the relay (Rerun has closed the FIFO); publish the file, or drop it (``keep=False``
        or a failed write). Raises WriteFailed for a write that failed."""
        for thread in self._threads:
            thread.join(CLOSE_TIMEOUT_S)
        stuck = any(thread.is_alive() for thread in self._threads)
        try:
            if self._writer is not None:
                if stuck or self.error is not None or not keep:
                    self._writer.abort()
                else:
                    self._writer.commit()
        except WriteFailed as exc:
            self.error = exc
        finally:
            if not stuck:
                shutil.rmtree(self.folder, ignore_errors=True)
        if stuck and self.error is None:
            self.error = self.target.failed(TimeoutError("the recording did not finish writing"))
        if self.error is not None:
            raise self.error

    def abandon(self) -> None:
        """Drop everything (the run failed before any recording was made)."""
        with contextlib.suppress(OSError):
            # a reader still waiting for the FIFO to be opened: open and close it once to release it
            fd = os.open(self.fifo, os.O_WRONLY | os.O_NONBLOCK)
            os.close(fd)
        with contextlib.suppress(WriteFailed):
            self.close(keep=False)
