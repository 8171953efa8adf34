"""What a controller is to the twin.

A controller sees the measured quat_wxyz and the desired quat_wxyz, once per control period,
and never MuJoCo's state. It commands either the virtual input u of eq. (5), which the actuator
shim turns into voltages by eq. (6), or the four motor voltages directly; either way the same
V_max limit follows.

Two kinds:
- :class:`CompiledController` (the paper's law, Quanser's LQR): its parameters and its state are
  float64 arrays and its control a compiled function, selected in the compiled core by ``kind``
  (:mod:`hover_twin.controllers.dispatch`). These run alone, in batches and in sweeps at the
  speed of compiled code.
- Anything with ``signal_names``, ``reset()`` and ``control(q_meas_wxyz, q_des_wxyz)`` (the
  :class:`Controller` protocol), written in plain Python: single runs only.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

OUTPUT_VIRTUAL = 0  # cmd[0:3] = u (eq. 5), then eq. (6)
OUTPUT_VOLTAGE = 1  # cmd[0:4] = V1..V4 in the twin's rotor numbering
U_NAMES = ("u1", "u2", "u3")


class Controller(Protocol):
    """A plain-Python controller. ``control`` returns (u1, u2, u3, *internals), or with
    ``output = "voltage"`` (V1, V2, V3, V4, *internals); ``signal_names`` starts with u1, u2, u3
    and names the internals after them."""

    signal_names: tuple[str, ...]

    def reset(self) -> None: ...

    def control(self, q_meas_wxyz, q_des_wxyz) -> tuple[float, ...]: ...


class SignalGroup(NamedTuple):
    """Internal signals a recording of a run shows together: entity ``controller/KEY``, a plot
    titled ``title`` [``unit``], one series per signal (named ``series``, or the signal names)."""

    key: str
    title: str
    signals: tuple[str, ...]
    unit: str = ""
    series: tuple[str, ...] | None = None

    @property
    def series_names(self) -> tuple[str, ...]:
        return self.series if self.series is not None else self.signals


class CompiledController:
    """Parameters, state layout and the compiled control of one controller (subclasses set them).

    ``kind``: the branch of :func:`hover_twin.controllers.dispatch.control`; ``output``:
    OUTPUT_VIRTUAL or OUTPUT_VOLTAGE; ``internal_names``: what the control writes into its
    ``internals`` array, in order; ``params``: float64 array read by the control;
    ``initial_state()``: the state at t = 0. ``signal_names`` = u1, u2, u3, then the internals
    (for a voltage controller u is eq. (5) of its command, formed by the core).
    """

    name: str = ""
    kind: int = -1
    output: int = OUTPUT_VIRTUAL
    internal_names: tuple[str, ...] = ()
    params: np.ndarray

    @property
    def signal_names(self) -> tuple[str, ...]:
        return U_NAMES + self.internal_names

    def initial_state(self) -> np.ndarray:
        raise NotImplementedError

    # the plain-Python protocol, through the compiled control (for tests and scripts)
    def reset(self) -> None:
        self._state = self.initial_state()

    def control(self, q_meas_wxyz, q_des_wxyz) -> tuple[float, ...]:
        """(cmd..., internals...): u1..u3 or V1..V4 by ``output``, as the Controller protocol."""
        from .dispatch import control

        if not hasattr(self, "_state"):
            self.reset()
        cmd = np.zeros(4)
        internals = np.zeros(len(self.internal_names))
        q = np.asarray(q_meas_wxyz, dtype=np.float64)
        qd = np.asarray(q_des_wxyz, dtype=np.float64)
        control(self.kind, self.params, self._state, q, qd, cmd, internals)
        width = 3 if self.output == OUTPUT_VIRTUAL else 4
        return tuple(cmd[:width].tolist()) + tuple(internals.tolist())
