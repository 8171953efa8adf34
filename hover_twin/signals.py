"""SIGINT and SIGTERM: one way to stop the twin, whatever it is doing.

SIGTERM is turned into an interrupt like SIGINT (:func:`terminate_as_interrupt`); work that must
not be cut in half (a chunk handed to every observer, a file being published) runs inside
:func:`interrupts_deferred`, which delivers a signal that came in when the block ends.
"""

from __future__ import annotations

import contextlib
import signal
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
