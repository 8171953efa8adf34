"""Every file the twin writes goes through here, and an output path is taken for what it is.

- A regular file or a new path: written under a temporary name in the same folder, then renamed
  onto the path, so a reader never sees half a file and a failure leaves the old one untouched.
- A symlink: the same, onto the file it points to; the link stays a link.
- A named pipe, a character device (``/dev/null``, a terminal) or ``-`` (standard output):
  written straight into it, no temporary file, no rename.

A write that fails (no space left, an I/O error, the folder removed) raises :class:`WriteFailed`,
which names the output (``flag``: the caller's argument, or the command line's flag), the path and
the OS error in one line; the temporary file is removed.
Temporary files alive at any moment are registered, so that a forced exit (a signal while a
write is stuck, :mod:`hover_twin.signals`) can remove them too.
"""

from __future__ import annotations

import contextlib
import os
import re
import stat
import sys
import tempfile
import threading
from pathlib import Path
from typing import IO, Iterator

from .errors import HoverTwinError

STDOUT = "-"

_live_temporaries: set[str] = set()
_lock = threading.Lock()


class OutputError(HoverTwinError, OSError):
    """An output path cannot be written (found before anything runs: bad input, exit code 2)."""


class WriteFailed(HoverTwinError, OSError):
    """A write failed while the work went on (exit code 3): the output's name, path and the OS error in one line."""

    def __init__(self, flag: str, path: str | Path, error: BaseException):
        reason = getattr(error, "strerror", None) or (str(error).splitlines()[0] if str(error) else type(error).__name__)
        found = re.search(r"errno (\d+)", reason, flags=re.IGNORECASE)
        if found:  # libraries (pyarrow) wrap the OS error in their own text: "... [errno 28] ..."
            reason = os.strerror(int(found.group(1)))
        super().__init__(f"{flag} {path}: {reason}", argument=flag)
        self.flag, self.path, self.error = flag, str(path), error


def remove_temporaries() -> None:
    """Remove every temporary file still being written (for an exit that cannot wait for them)."""
    with _lock:
        names = list(_live_temporaries)
        _live_temporaries.clear()
    for name in names:
        with contextlib.suppress(OSError):
            os.unlink(name)


class Target:
    """An output path and what it is: ``kind`` is "file" (temporary name, then rename onto
    ``final``, the symlink's target for a link) or "stream" (a FIFO, a character device, ``-``)."""

    def __init__(self, path: str | Path, flag: str):
        self.flag = flag
        self.path = str(path)
        self.stdout = self.path == STDOUT
        self.final = Path(self.path)
        if self.stdout:
            self.kind = "stream"
            return
        p = Path(self.path)
        if p.is_symlink():
            self.final = Path(os.path.realpath(p))
        try:
            mode = os.stat(self.final).st_mode
        except FileNotFoundError:
            mode = None
        except OSError as exc:
            raise OutputError(f"{flag}: cannot use {self.path}: {exc.strerror}", argument=flag) from exc
        if mode is not None and stat.S_ISDIR(mode):
            raise OutputError(f"{flag}: {self.path} is a directory", argument=flag)
        self.kind = "stream" if mode is not None and (stat.S_ISFIFO(mode) or stat.S_ISCHR(mode)) else "file"

    @property
    def streamed(self) -> bool:
        return self.kind == "stream"

    def check(self) -> "Target":
        """Fail before any work if the path cannot be written: folder missing, not a folder, read-only."""
        if self.stdout:
            return self
        if self.streamed:
            if not os.access(self.final, os.W_OK):
                raise OutputError(f"{self.flag}: cannot write to {self.path}: permission denied", argument=self.flag)
            return self
        folder = self.final.parent if str(self.final.parent) else Path(".")
        if not folder.exists():
            raise OutputError(f"{self.flag}: folder does not exist: {folder}", argument=self.flag)
        if not folder.is_dir():
            raise OutputError(f"{self.flag}: not a folder: {folder}", argument=self.flag)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise OutputError(f"{self.flag}: folder is not writable: {folder}", argument=self.flag)
        return self

    def failed(self, error: BaseException) -> WriteFailed:
        return WriteFailed(self.flag, self.path, error)


def check_writable(path: str | Path, flag: str) -> Target:
    return Target(path, flag).check()


def _new_temporary(final: Path) -> tuple[int, str]:
    fd, name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".part", dir=final.parent if str(final.parent) else ".")
    with _lock:
        _live_temporaries.add(name)
    return fd, name


def _forget(name: str) -> None:
    with _lock:
        _live_temporaries.discard(name)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(name)


def _publish(name: str, final: Path) -> None:
    """Rename a finished temporary file onto ``final`` with the permissions a new file would get
    (mkstemp makes it 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(name, 0o666 & ~umask)
    os.replace(name, final)
    with _lock:
        _live_temporaries.discard(name)


class Writer:
    """An open output: ``file`` to write to; :meth:`commit` publishes it, :meth:`abort` drops it.

    Every OSError of a write through :meth:`write` becomes :class:`WriteFailed`."""

    def __init__(self, target: Target, binary: bool = False):
        self.target = target
        self.temporary: str | None = None
        mode = "wb" if binary else "w"
        try:
            if target.stdout:
                self.file: IO = sys.stdout.buffer if binary else sys.stdout
            elif target.streamed:
                self.file = open(target.final, mode, **({} if binary else {"newline": ""}))
            else:
                fd, self.temporary = _new_temporary(target.final)
                self.file = os.fdopen(fd, mode, **({} if binary else {"newline": ""}))
        except OSError as exc:
            raise target.failed(exc) from None

    def write(self, data) -> None:
        try:
            self.file.write(data)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise self.target.failed(exc) from None

    def flush(self) -> None:
        try:
            self.file.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise self.target.failed(exc) from None

    def commit(self) -> None:
        """Everything written: flush it; publish a temporary file onto the path."""
        try:
            if self.target.stdout:
                self.file.flush()
                return
            self.file.close()
            if self.temporary is not None:
                _publish(self.temporary, self.target.final)
                self.temporary = None
        except BrokenPipeError:
            raise
        except OSError as exc:
            self.abort()
            raise self.target.failed(exc) from None

    def abort(self) -> None:
        """Drop what was written to a temporary file; a stream keeps what it got."""
        if not self.target.stdout:
            with contextlib.suppress(OSError):
                self.file.close()
        if self.temporary is not None:
            _forget(self.temporary)
            self.temporary = None


@contextlib.contextmanager
def atomic_path(path: str | Path | Target, flag: str = "output") -> Iterator[Path]:
    """A path for a writer that wants one (pyarrow, Rerun): a temporary name beside a file target,
    published when the block succeeds; a stream target's own path. Failures become WriteFailed."""
    target = path if isinstance(path, Target) else Target(path, flag)
    if target.stdout:
        raise OutputError(f"{target.flag}: this format cannot be written to standard output", argument=target.flag)
    if target.streamed:
        try:
            yield target.final
        except OSError as exc:
            if isinstance(exc, WriteFailed):
                raise
            raise target.failed(exc) from None
        return
    try:
        fd, name = _new_temporary(target.final)
        os.close(fd)
    except OSError as exc:
        raise target.failed(exc) from None
    try:
        yield Path(name)
        _publish(name, target.final)
    except BaseException as exc:
        _forget(name)
        if isinstance(exc, OSError) and not isinstance(exc, WriteFailed):
            raise target.failed(exc) from None
        raise


def write_text(path: str | Path, text: str, flag: str = "output") -> None:
    """A whole text file (a report), through the same rules as every other output."""
    writer = Writer(Target(path, flag))
    try:
        writer.write(text)
    except BaseException:
        writer.abort()
        raise
    writer.commit()


def figure_format(path: str | Path) -> str:
    """The format of a figure written to ``path``: its suffix (png without one)."""
    return Path(str(path)).suffix.lstrip(".").lower() or "png"


def check_figure_format(path: str | Path, flag: str) -> None:
    """OutputError (before any work) for a figure path whose format matplotlib does not write."""
    from matplotlib.backend_bases import FigureCanvasBase

    supported = FigureCanvasBase.get_supported_filetypes()
    if figure_format(path) not in supported:
        raise OutputError(f"{flag}: {path}: not a figure format matplotlib writes (one of .{', .'.join(sorted(supported))})", argument=flag)


def check_distinct(*outputs: tuple[str | Path | None, str]) -> None:
    """OutputError if two outputs (path, flag) name the same file: the second would replace the first."""
    seen: dict[str, str] = {}
    for path, flag in outputs:
        if path is None or str(path) == STDOUT:
            continue
        key = os.path.realpath(path)
        if key in seen:
            raise OutputError(f"{flag}: {path} is also {seen[key]}'s output", argument=flag)
        seen[key] = flag


def save_figure(figure, path: str | Path, flag: str = "output", **options) -> None:
    """A matplotlib figure to ``path`` (format from its name), atomically."""
    with atomic_path(path, flag) as tmp:
        figure.savefig(tmp, format=figure_format(path), **options)
