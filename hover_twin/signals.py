"""SIGINT and SIGTERM: one way to stop the twin, whatever it is doing.

SIGTERM is turned into an interrupt like SIGINT (:func:`terminate_as_interrupt`); work that must
not be cut in half (a chunk handed to every observer, a file being published) runs inside
:func:`interrupts_deferred`, which delivers a signal that came in when the block ends.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading


class Terminate(KeyboardInterrupt):
    """SIGTERM, handled like SIGINT: stop, keep what is finished."""


def raise_terminate(signum, frame):
    raise Terminate()


@contextlib.contextmanager
def terminate_as_interrupt():
    """SIGTERM raises :class:`Terminate` (a KeyboardInterrupt) while the block runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, raise_terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def interrupts_deferred():
    """Hold SIGINT and SIGTERM until the block is done, then deliver them to the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: pending.append(signum)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in pending[:1]:
            handler = previous[sig]
            if callable(handler):
                handler(sig, None)
            elif handler == signal.SIG_DFL and sig == signal.SIGTERM:
                signal.raise_signal(sig)


STUCK_EXIT_DEADLINE_S = 4.0  # after SIGINT/SIGTERM the process is gone within this, even if a write hangs


@contextlib.contextmanager
def exit_deadline(deadline_s: float = STUCK_EXIT_DEADLINE_S, exit_code: int = 130):
    """While the block runs, a signal that the main thread cannot act on in time (stuck in a
    write, a flush or a library's sink, where Python cannot deliver it) still ends the process:
    the C-level handler wakes a watchdog thread through ``signal.set_wakeup_fd``; if the process
    is still here ``deadline_s`` later, the watchdog removes the temporary files being written,
    says so in one line and exits with ``exit_code``. A normal interrupt is handled by the main
    thread long before that."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    import socket

    from .files import remove_temporaries

    reader, writer = socket.socketpair()
    writer.setblocking(False)
    try:
        previous_fd = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    except ValueError:  # not the main thread of the main interpreter after all
        reader.close()
        writer.close()
        yield
        return
    done = threading.Event()

    def watch():
        try:
            got = reader.recv(1)
        except OSError:
            return
        if not got or done.wait(deadline_s):
            return
        remove_temporaries()
        with contextlib.suppress(Exception):
            os.write(sys.stderr.fileno(), b"hover-twin: interrupted; an output did not finish in time and was dropped\n")
        os._exit(exit_code)

    watchdog = threading.Thread(target=watch, name="hover-twin exit deadline", daemon=True)
    watchdog.start()
    try:
        yield
    finally:
        done.set()
        signal.set_wakeup_fd(previous_fd)
        writer.close()  # wakes the watchdog with nothing to read
        reader.close()
