"""python -m hover_twin: the hover-twin command."""

from .cli import entry_point

entry_point()
