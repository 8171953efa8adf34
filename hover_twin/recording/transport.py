"""Where a recording goes: an .rrd file, a spawned viewer, a gRPC server; and opening a file in
the viewer.

Tests replace ``SPAWN_PORT`` and ``launch_viewer`` on this module (``transport.SPAWN_PORT = ...``):
:func:`spawn_viewer` and :func:`view` read them from here at call time.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import urllib.parse
import uuid
from pathlib import Path
from typing import Iterator

import rerun as rr

from ..errors import HoverTwinError
from ..files import Target, WriteFailed
from ..params import RunConfig
from ..result import SimResult
from ..signals import interrupts_deferred
from ..core.simulation import simulate
from .layout import blueprint
from .rrd_output import RrdOutput
from .sink import DEFAULT_BATCH_S, DEFAULT_LATENCY_S, RecordingSink, new_recording, threaded_by_default

DEFAULT_GRPC_URL = "rerun+http://127.0.0.1:9876/proxy"
SPAWN_PORT = 9876  # where ``--spawn`` starts the viewer (Rerun's default)
SWITCH_INTERVAL_S = 0.0005  # sys.setswitchinterval while a threaded sink runs beside the simulation


class RecordingError(HoverTwinError, ValueError):
    """A recording option cannot be used (bad URL, no server); one line for the user."""


def rerun_binary() -> str | None:
    """The ``rerun`` CLI/viewer binary that rerun-sdk installs (``$RERUN_CLI_PATH`` first), or None."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    try:
        import rerun_cli

        bundled = Path(rerun_cli.__file__).resolve().parent / "rerun"
        if bundled.is_file():
            return str(bundled)
    except ImportError:
        pass
    return shutil.which("rerun")


def grpc_url(text: str | None) -> str:
    """A gRPC proxy URL from ``connect``: none = the default, a port = on 127.0.0.1."""
    if text is None or text == "":
        return DEFAULT_GRPC_URL
    if text.isdigit():
        port = int(text)
        if not 0 < port < 65536:
            raise RecordingError(f"connect: port out of range: {text}", argument="connect")
        return f"rerun+http://127.0.0.1:{port}/proxy"
    try:
        rr.GrpcSink(text)
    except Exception as exc:
        raise RecordingError(f"connect: {str(exc).splitlines()[0]}", argument="connect") from exc
    return text


def check_reachable(url: str, timeout_s: float = 2.0, flag: str = "connect") -> None:
    """Fail before simulating if nothing listens at the URL's host and port."""
    parsed = urllib.parse.urlsplit(url.replace("rerun+", "", 1).replace("rerun://", "https://", 1))
    host = parsed.hostname or "127.0.0.1"
    try:
        port = parsed.port or (443 if parsed.scheme == "https" else 80)
    except ValueError:
        raise RecordingError(f"{flag}: bad port in {url}", argument=flag) from None
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise RecordingError(f"{flag}: no Rerun server at {url} ({exc.strerror or exc})", argument=flag) from exc


def spawn_viewer(rec: rr.RecordingStream, port: int | None = None) -> str:
    """Start a Rerun viewer listening on ``port`` (default ``SPAWN_PORT``; reused if one runs
    there); return its proxy URL."""
    port = SPAWN_PORT if port is None else port
    try:
        rr.spawn(port=port, connect=False, executable_path=rerun_binary(), recording=rec)
    except Exception as exc:
        raise RecordingError(f"spawn: cannot start the viewer: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", argument="spawn") from exc
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    try:  # rr.spawn waits for the port a few seconds and only warns: a viewer without a display dies
        check_reachable(url, timeout_s=1.0, flag="spawn")
    except RecordingError:
        raise RecordingError(f"spawn: the viewer did not start listening on port {port} (no display?)", argument="spawn") from None
    return url


@contextlib.contextmanager
def open_recording(
    config: RunConfig,
    *,
    rrd: Path | str | None = None,
    spawn: bool = False,
    connect: str | None = None,
    plant=None,
    recording_id: str | uuid.UUID | None = None,
    batch_s: float = DEFAULT_BATCH_S,
    latency_s: float = DEFAULT_LATENCY_S,
    flush_timeout_s: float = 30.0,
    threaded: bool | None = None,
    timing: bool = False,
) -> Iterator[RecordingSink]:
    """A recording stream with the requested sinks and the default blueprint; yields its sink.

    ``rrd``: a path (or :class:`~hover_twin.files.Target`) taken for what it is (:mod:`.rrd_output`):
    a file is published only after the stream is closed (footer written), so a crash never leaves
    a half file under the final name. The block ending normally or by KeyboardInterrupt (what was
    sent is a valid recording) keeps it; any other exception drops it. A failed write raises
    :class:`~hover_twin.files.WriteFailed` when the recording is closed. Interrupts are held
    while it is closed (for a few seconds at most: :func:`hover_twin.signals.exit_deadline`).
    ``spawn``: start a viewer and stream to it. ``connect``: a gRPC proxy URL to stream to.
    ``plant``: the compiled model the run uses (default: the one ``simulate`` would build).
    ``threaded``: send from a worker thread (default: :func:`~.sink.threaded_by_default`).
    ``timing``: the blueprint has the real-time server's Timing tab.
    """
    target = rrd if isinstance(rrd, Target) else (Target(rrd, "rrd") if rrd is not None else None)
    if target is not None and target.stdout:
        raise RecordingError(f"{target.flag}: a recording cannot go to standard output; give a path, a FIFO or a device", argument=target.flag)
    output = RrdOutput(target) if target is not None else None
    rec = sink = None
    previous_switch = None
    try:
        rec = new_recording(config, recording_id=recording_id)
        urls = []
        if spawn:
            urls.append(spawn_viewer(rec))
        if connect is not None:
            urls.append(grpc_url(connect))
        sinks = [rr.FileSink(output.fifo)] if output is not None else []
        sinks += [rr.GrpcSink(url) for url in dict.fromkeys(urls)]  # no duplicate sinks
        rec.set_sinks(*sinks, default_blueprint=blueprint(disturbance=config.disturbance.active, timing=timing, controller=config.controller.name))
        if threaded is None:
            threaded = threaded_by_default()
        sink = RecordingSink(rec, config, plant=plant, batch_s=batch_s, latency_s=latency_s, threaded=threaded)
        if threaded:
            # the run comes back for the GIL between chunks while the sink's thread holds it: a short
            # switch interval keeps that wait short (5 ms by default; measured: 200 s runs +30 % -> +15 %)
            previous_switch = sys.getswitchinterval()
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        if output is not None:
            sink.output_error = lambda: output.error
        yield sink
    except BaseException as exc:
        keep = isinstance(exc, KeyboardInterrupt)
        if previous_switch is not None:
            sys.setswitchinterval(previous_switch)
        with interrupts_deferred():
            if sink is not None:
                sink.close(raise_error=False)  # what was handed over is sent first
            if rec is not None:
                rec.disconnect()
            if output is not None:
                if rec is None:
                    output.abandon()
                else:
                    with contextlib.suppress(WriteFailed):
                        output.close(keep=keep)
        raise
    else:
        if previous_switch is not None:
            sys.setswitchinterval(previous_switch)
        with interrupts_deferred():
            sink.close()
            if urls:
                _flush_quietly(rec, flush_timeout_s)
            rec.disconnect()  # closes the FIFO: footer written
            if output is not None:
                output.close()  # published, or WriteFailed


def _flush_quietly(rec: rr.RecordingStream, timeout_s: float) -> None:
    try:
        rec.flush(timeout_sec=timeout_s)
    except Exception as exc:  # a viewer that went away must not cost the run's files
        print(f"hover-twin: warning: streaming: {str(exc).splitlines()[0] if str(exc) else exc}", file=sys.stderr)


def record_run(config: RunConfig, *, plant=None, **sinks) -> SimResult:
    """Simulate ``config`` and record it to Rerun as it runs: the same run as :func:`~hover_twin.core.simulation.simulate`.

    Args:
        config: The run.
        plant: The compiled model to run on (default: the one ``simulate`` would build).
        **sinks: Where the recording goes, as :func:`open_recording` takes them: ``rrd`` (a path,
            FIFO or device for an ``.rrd`` file, published complete once the run ends),
            ``spawn=True`` (start a viewer and stream to it), ``connect`` (a gRPC proxy URL or a
            port on 127.0.0.1 to stream to); and its tuning keywords (``recording_id``,
            ``batch_s``, ``latency_s``, ``threaded``, ...).

    Returns:
        The run's result, as ``simulate`` returns it.

    Raises:
        RecordingError: A sink cannot be used (a bad URL or port, no server listening, a viewer
            that does not start, standard output as the ``.rrd``), before the run starts.
        hover_twin.files.OutputError: The ``.rrd`` path cannot be written.
        hover_twin.files.WriteFailed: Writing the ``.rrd`` file failed (raised when it is closed).
    """
    with open_recording(config, plant=plant, **sinks) as sink:
        result = simulate(config, plant=plant, on_chunk=sink, chunk_periods=sink.chunk_periods)
        sink.finish(result)
    return result


def is_rrd(path: Path | str) -> bool:
    """Whether ``path`` starts like a Rerun recording (magic ``RRF``)."""
    try:
        with open(path, "rb") as f:
            return f.read(3) == b"RRF"
    except OSError:
        return False


def launch_viewer(argv: list[str]) -> int:
    """Run the viewer binary with ``argv`` and wait for it (a seam for tests)."""
    return subprocess.call(argv)


def view(path: Path | str) -> int:
    """Open a recording in the Rerun viewer (the one rerun-sdk installs) and wait for it to close.

    Args:
        path: An ``.rrd`` file.

    Returns:
        The viewer's exit code.

    Raises:
        RecordingError: No such file, a directory, not a Rerun recording, no viewer installed, or
            no display to show it on.
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"view: no such file: {path}")
    if path.is_dir():
        raise RecordingError(f"view: {path} is a directory")
    if not is_rrd(path):
        raise RecordingError(f"view: {path} is not a Rerun recording (.rrd)")
    binary = rerun_binary()
    if binary is None:
        raise RecordingError("view: the Rerun viewer is not installed (it comes with rerun-sdk)")
    if sys.platform.startswith("linux") and not any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        raise RecordingError(f"view: no display here (DISPLAY and WAYLAND_DISPLAY unset); try: rerun --web-viewer {path}")
    return launch_viewer([binary, str(path)])
