"""The root of the twin's exceptions: ``except hover_twin.HoverTwinError`` catches every error the
package raises on purpose (a bad config, model, log or output path, a fit that failed, a cluster
that refused), each a one-line message. Each class also derives from the built-in a caller would
expect (``ValueError`` for bad input, ``OSError`` for an output, ``TimeoutError``, ``RuntimeError``).

A message names what it is about as the Python caller wrote it: the argument (``model: ...``,
``out PATH: ...``, ``fit keys: ...``) or the config key (``plant.inertia: ...``), never a
command-line flag; ``argument`` holds the leading name where there is one, and the command line
says its own flag there instead (:func:`hover_twin.cli.common.one_line`).

Plain Python, no imports: the command line and the config reader load it before anything heavy.
"""

from __future__ import annotations

__all__ = ["HoverTwinError"]


class HoverTwinError(Exception):
    """An error of the twin, as one line for the user.

    Args:
        *args: As ``Exception``'s: the message first.
        argument: The name the message starts with, of the argument it is about (``"model"``,
            ``"out"``), or None (a config key or no single argument).

    Attributes:
        argument: As given (None by default).
    """

    argument: str | None = None

    def __init__(self, *args, argument: str | None = None):
        super().__init__(*args)
        if argument is not None:
            self.argument = argument
