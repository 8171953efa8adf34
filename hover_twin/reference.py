"""Desired attitude trajectories: eq. (46) on one axis plus constant steps, Quanser's square waves,
or a recorded reference (a QUARC folder's desired angles, or a CSV of them) interpolated at t."""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from .params import AXES, ScenarioParams
from .quat import from_euler_array


@lru_cache(maxsize=8)
def _reference_table(path: str, stamp: tuple) -> tuple[np.ndarray, np.ndarray]:
    from .logs import read_reference

    log = read_reference(Path(path))
    return log.time_s - log.time_s[0], np.radians(log.desired_deg)


def reference_table(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(time_s from the log's start, (n, 3) desired roll, pitch, yaw in rad) of a reference log; LogError."""
    from .logs import LogError

    p = Path(path)
    try:
        if p.is_file():
            st = p.stat()
            stamp: tuple = (st.st_mtime_ns, st.st_size)
        else:  # every file of a folder: a file removed or replaced by an older one is a new reference too
            stamp = tuple(sorted((f.name, s.st_mtime_ns, s.st_size) for f in p.iterdir() for s in (f.stat(),)))
    except (OSError, ValueError):
        raise LogError(f"{p}: no such reference file or folder") from None
    return _reference_table(os.fspath(p), stamp)


def reference_duration_s(path: str | Path, control_dt: float) -> float:
    """How long a run on this reference lasts: its samples' span plus one sample, in whole control periods."""
    t, _ = reference_table(path)
    step = float(np.median(np.diff(t))) if t.size >= 2 else control_dt
    return max(1, int((t[-1] + step) / control_dt + 1e-6)) * control_dt


def square_wave(amplitude: float, period_s: float, phase_s: float, t: np.ndarray) -> np.ndarray:
    """+A over the first half of each period after the phase delay, -A over the second (and before the delay)."""
    local = np.mod(t - phase_s, period_s)
    return np.where((t >= phase_s) & (local < 0.5 * period_s), amplitude, -amplitude)


def desired_euler(scenario: ScenarioParams, time_s: np.ndarray) -> np.ndarray:
    """(N, 3) desired Z-Y-X Euler angles [roll, pitch, yaw] in radians at ``time_s``."""
    t = np.asarray(time_s, dtype=float)
    if scenario.name == "file":
        ref_t, ref = reference_table(scenario.reference)
        return np.column_stack([np.interp(t, ref_t, ref[:, i]) for i in range(3)])
    euler_deg = np.tile(np.asarray(scenario.step_deg, dtype=float), (t.size, 1))
    if scenario.name == "square":
        for i in range(3):
            euler_deg[:, i] += square_wave(scenario.square_amplitude_deg[i], scenario.square_period_s[i], scenario.square_phase_s[i], t)
    if scenario.track_axis in AXES:
        axis = AXES.index(scenario.track_axis)
        euler_deg[:, axis] += scenario.amplitude_deg * np.sin(scenario.frequency * t)
    return np.radians(euler_deg)


def desired_quat(scenario: ScenarioParams, time_s: np.ndarray) -> np.ndarray:
    """(N, 4) desired quat_wxyz at ``time_s``, with w >= 0 (the references stay far from 180 deg)."""
    return from_euler_array(desired_euler(scenario, time_s))
