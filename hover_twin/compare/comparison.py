"""The log's references replayed in closed loop on the twin, and the twin's angles against the rig's."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .. import quat
from ..controllers import make_controller
from ..controllers.base import OUTPUT_VIRTUAL
from ..core.actuator import actuate
from ..logs import FlightLog, LogError
from ..params import RunConfig, ScenarioParams
from ..plant import DEFAULT_MODEL, cached_plant
from ..result import SimResult
from ..core.simulation import simulate
from .prediction import DEFAULT_HORIZONS_S, Prediction, predict

AXES = ("roll", "pitch", "yaw")


def replay_config(base: RunConfig, log: FlightLog, controller: str | None = None) -> RunConfig:
    """``base`` on the log's references (scenario file), from its first measured attitude, for its length."""
    if log.desired_deg is None:
        raise LogError(f"{log.path.name}: no desired angles (roll/pitch/yaw_des_deg): nothing to replay in closed loop")
    periods = base.rates.periods(log.n * log.dt)
    scenario = ScenarioParams.preset(
        "file",
        reference=str(log.path),
        duration=periods * base.rates.control_dt,
        initial_euler_deg=tuple(float(a) for a in log.angles_deg[0]),
    )
    out = dataclasses.replace(base, scenario=scenario)
    if controller is not None:
        out = dataclasses.replace(out, controller=dataclasses.replace(base.controller, name=controller))
    return out


def axis_difference(twin_deg: np.ndarray, rig_deg: np.ndarray) -> np.ndarray:
    """twin minus rig per axis, yaw wrapped to (-180, 180]."""
    d = np.asarray(twin_deg, dtype=float) - np.asarray(rig_deg, dtype=float)
    d[:, 2] = np.degrees(quat.wrap_angle(np.radians(d[:, 2])))
    return d


def rms(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(a**2, axis=0)) if a.shape[0] else np.full(a.shape[1:], np.nan)


def peak(a: np.ndarray) -> np.ndarray:
    return np.abs(a).max(axis=0) if a.shape[0] else np.full(a.shape[1:], np.nan)


def controller_voltages(config: RunConfig, log: FlightLog) -> np.ndarray:
    """(n, 4) what the twin's controller commands when fed the log's measured and desired angles, limited
    to [0, V_max] as the rig's amplifiers do (for a virtual-input controller: after eq. 6)."""
    ctl = make_controller(config)
    ctl.reset()
    q_meas = quat.from_euler_array(np.radians(log.angles_deg))
    q_des = quat.from_euler_array(np.radians(log.desired_deg))
    out = np.empty((log.n, 4))
    cmd, u, scratch = np.zeros(4), np.zeros(3), np.zeros(4)
    for k in range(log.n):
        c = ctl.control(q_meas[k], q_des[k])
        cmd[: 3 if ctl.output == OUTPUT_VIRTUAL else 4] = c[: 3 if ctl.output == OUTPUT_VIRTUAL else 4]
        actuate(ctl.output, cmd, config.actuator.bias_voltage, config.actuator.max_voltage, out[k], u, scratch)
    return out


CONTROLLER_MISMATCH_V = 0.5  # RMS per rotor: a controller further off than this is not the one that ran


def controller_warning(config: RunConfig, log: FlightLog) -> str | None:
    """One line when the configured controller, fed the logged angles, misses the logged voltages."""
    if log.desired_deg is None or not np.isfinite(log.voltage_V).all():
        return None
    miss = rms(controller_voltages(config, log) - log.voltage_V)
    if miss.max() <= CONTROLLER_MISMATCH_V:
        return None
    return (
        f"warning: the configured {config.controller.name} controller, fed the log's angles, misses its voltages by "
        f"{' / '.join(f'{v:.2f}' for v in miss)} V RMS (V1..V4): it is not the controller that ran "
        "(set its gains, bias and limits in the config)"
    )


@dataclass(frozen=True)
class Comparison:
    """The twin against a rig's log (:func:`compare_log`); n is the rows both have.

    Attributes:
        log: The rig's log.
        config: The replay's configuration (the base on the log's references, from its first attitude).
        twin: The closed-loop run of the replay.
        from_s: The start of the held-out part, s from the log's start.
        difference_deg: (n, 3) twin minus rig encoder angles, roll, pitch, yaw (yaw wrapped), deg.
        controller_voltage_V: (n, 4) the twin's controller fed the logged angles, V.
        predictions: The open-loop predictions, one per horizon.
    """

    log: FlightLog
    config: RunConfig  # the replay's
    twin: SimResult
    from_s: float  # start of the held-out part
    difference_deg: np.ndarray  # (n, 3) twin minus rig encoder angles
    controller_voltage_V: np.ndarray  # (n, 4) the twin's controller on the logged angles
    predictions: tuple[Prediction, ...]

    @property
    def time_s(self) -> np.ndarray:
        """(n,) time from the log's start, s."""
        return self.log.time_s[: self.difference_deg.shape[0]] - self.log.time_s[0]

    @property
    def held_out(self) -> np.ndarray:
        """(n,) bool: the rows at or after ``from_s``."""
        return self.time_s >= self.from_s - 1e-9

    def rms_deg(self, held_out: bool = False) -> np.ndarray:
        """The RMS of the twin-minus-rig angles.

        Args:
            held_out: Over the held-out rows only (else over all).

        Returns:
            (3,) roll, pitch, yaw, deg (NaN over no rows).
        """
        d = self.difference_deg
        return rms(d[self.held_out] if held_out else d)

    def max_deg(self, held_out: bool = False) -> np.ndarray:
        """The largest |twin - rig| angle.

        Args:
            held_out: Over the held-out rows only (else over all).

        Returns:
            (3,) roll, pitch, yaw, deg (NaN over no rows).
        """
        d = self.difference_deg
        return peak(d[self.held_out] if held_out else d)

    def controller_rms_V(self) -> np.ndarray:
        """The twin's controller on the logged angles against the logged voltages.

        Returns:
            (4,) RMS difference per rotor, V.
        """
        return rms(self.controller_voltage_V - self.log.voltage_V)

    def zero_voltage_fraction(self) -> tuple[float, float]:
        """How often a motor sat at exactly 0 V.

        Returns:
            The share of the motor-periods at 0 V of the rig and of the twin, as (rig, twin).
        """
        n = self.difference_deg.shape[0]
        return float((self.log.voltage_V[:n] == 0).mean()), float((self.twin.voltage_V[:n] == 0).mean())


def compare_log(
    log: FlightLog, base: RunConfig, *, controller: str | None = None, from_s: float = 0.0,
    horizons_s: tuple[float, ...] = DEFAULT_HORIZONS_S, model_path=None,
) -> Comparison:  # fmt: skip
    """Replay ``log`` on the twin of ``base`` in closed loop and open loop; see :class:`Comparison`.

    Args:
        log: The rig's log, with its references (``desired_deg``).
        base: The twin: plant, sensor and the controller the rig ran (its gains, bias, limits).
        controller: Another controller name to replay with (default: the config's).
        from_s: The start of the held-out part, s from the log's start (the part a fit did not see).
        horizons_s: The open-loop prediction horizons, s (:func:`~.prediction.predict`).
        model_path: The MJCF to run on (default: the packaged one).

    Returns:
        The closed-loop run (``twin``) on the log's references from its first attitude, the
        twin-minus-rig encoder angles (``difference_deg``, (n, 3) deg), the twin's controller fed
        the logged angles (``controller_voltage_V``, (n, 4) V), and one open-loop
        :class:`~.prediction.Prediction` per horizon.

    Raises:
        hover_twin.logs.LogError: The log has no references (desired angles) to replay.
    """
    config = replay_config(base, log, controller)
    plant = cached_plant(config.plant, config.rates, model_path or DEFAULT_MODEL)
    twin = simulate(config, plant=plant)
    n = min(twin.time_s.size, log.n)
    diff = axis_difference(twin.euler_meas_deg[:n], log.angles_deg[:n])
    volts = controller_voltages(config, log)
    predictions = tuple(predict(log, config, h, from_s=from_s, model_path=model_path or DEFAULT_MODEL) for h in horizons_s)
    return Comparison(log, config, twin, from_s, diff, volts, predictions)
