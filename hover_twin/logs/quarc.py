"""A real rig's QUARC log: the seven To-Workspace MAT files of Quanser's 3 DOF Hover lab.

Each file holds one (n, 3) or (n, 2) real array with time first (MAT v5 or v7, read with
``scipy.io.loadmat``; v7.3, which is HDF5, is refused by name): angles as [t, desired, measured] in
degrees, voltages as [t, V]. QUARC's and Simulink's To-File blocks write the same table transposed,
(3, n) or (2, n) with time in the first row; the reader takes either. Mapped onto the twin: front =
rotor 3 (-x_B), back = rotor 1 (+x_B), left = rotor 2 (-y_B), right = rotor 4 (+y_B); roll and pitch
as logged; yaw negated (Quanser's yaw encoder counts the other way).

Files and variables named otherwise (a To-File block's ``ans`` in ``untitled.mat``) are mapped by a
``log-map.toml`` in the folder: one optional table per signal, ``[roll] file = "..." variable = "..."``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from ..files import atomic_path
from .flight import FlightLog, LogError, check_time

# file stem -> variable; angles roll, pitch, yaw, then voltages of rotors 1..4 (back, left, front, right)
ANGLE_SIGNALS = ("roll", "pitch", "yaw")
VOLTAGE_SIGNALS = ("Vb", "Vl", "Vf", "Vr")
QUARC_FILES = tuple(f"sample_data_{s}.mat" for s in ANGLE_SIGNALS + VOLTAGE_SIGNALS)
YAW_SIGN = -1.0  # twin yaw = YAW_SIGN * Quanser yaw
TIME_TOLERANCE_S = 1e-9
MAP_FILE = "log-map.toml"  # in a QUARC folder: other file and variable names per signal
MAP_KEYS = ("file", "variable")


def default_names(signal: str) -> tuple[str, str]:
    """(file name, variable) of a signal as Quanser's lab files name it."""
    return f"sample_data_{signal}.mat", f"data_{signal}"


def read_map(folder: Path) -> dict[str, tuple[str, str]]:
    """Signal -> (file name, variable) of a folder: Quanser's names, overridden by its ``log-map.toml``."""
    names = {s: default_names(s) for s in ANGLE_SIGNALS + VOLTAGE_SIGNALS}
    path = folder / MAP_FILE
    if not path.is_file():
        return names
    where = f"{folder.name}/{MAP_FILE}"
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise LogError(f"{where}: not readable TOML ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    for signal, table in doc.items():
        if signal not in names:
            raise LogError(f"{where}: unknown signal [{signal}] (expected {', '.join(names)})")
        if not isinstance(table, dict):
            raise LogError(f"{where}: {signal} must be a table [{signal}] with file and/or variable")
        for key, value in table.items():
            if key not in MAP_KEYS:
                raise LogError(f"{where}: [{signal}] unknown key {key} (expected file, variable)")
            if not isinstance(value, str) or not value or (key == "file" and Path(value).name != value):
                raise LogError(f"{where}: [{signal}] {key} must be a non-empty name{' of a file in the folder' if key == 'file' else ''}, got {value!r}")
        file, variable = names[signal]
        names[signal] = (table.get("file", file), table.get("variable", variable))
    return names


def _load(folder: Path, signal: str, columns: int, names: tuple[str, str]) -> np.ndarray:
    from scipy.io import loadmat

    file, key = names
    path = folder / file
    where = f"{folder.name}/{path.name}"
    if not path.is_file():
        expected = ", ".join(QUARC_FILES) if file == default_names(signal)[0] else f"{file} for {signal}, as {MAP_FILE} says"
        raise LogError(f"{folder}: not a QUARC log: missing {path.name} (expected {expected})")
    v73 = f"{where}: a MAT v7.3 (HDF5) file, which the twin does not read: save it with -v7 (save(FILE, VAR, '-v7'))"
    if _is_hdf5(path):  # scipy reads MAT v4 to v7 only, and h5py is no dependency
        raise LogError(v73)
    try:
        content = loadmat(path)
    except NotImplementedError:  # scipy's own answer to v7.3
        raise LogError(v73) from None
    except Exception as exc:  # not a MAT file at all: scipy's parser fails in many ways (IndexError, zlib.error)
        size = path.stat().st_size
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        reason = f"only {size} bytes" if size < MAT_HEADER_BYTES else text
        raise LogError(f"{where}: not a readable MAT file ({reason})") from None
    if key not in content:
        found = [k for k in content if not k.startswith("__")]
        raise LogError(f"{where}: no variable {key} (found {', '.join(found) or 'none'})")
    a = np.asarray(content[key])
    if a.ndim == 2 and a.shape[1] != columns and a.shape[0] == columns:
        a = a.T  # To-File orientation: time in the first row, one column per sample
    if a.ndim != 2 or a.shape[1] != columns or a.shape[0] < 2 or not np.issubdtype(a.dtype, np.number):
        raise LogError(f"{where}: {key} is {a.dtype} of shape {a.shape}, expected (n >= 2, {columns}) or ({columns}, n) numbers")
    if np.issubdtype(a.dtype, np.complexfloating):  # a cast would drop the imaginary part without a word
        raise LogError(f"{where}: {key} is complex ({a.dtype}), expected real numbers")
    a = a.astype(np.float64)
    if not np.isfinite(a).all():
        row = int(np.argwhere(~np.isfinite(a))[0][0])
        raise LogError(f"{where}: {key} is not finite in row {row + 1}")
    check_time(where, a[:, 0], "row")
    return a


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
MAT_HEADER_BYTES = 128  # MAT v5/v7 text header, subsystem offset, version, endian; v7.3 puts HDF5 after 512


def _is_hdf5(path: Path) -> bool:
    """A MAT v7.3 file (an HDF5 file with MATLAB's header, version 0x0200) or a bare HDF5 file."""
    try:
        with path.open("rb") as f:
            head = f.read(512 + len(HDF5_SIGNATURE))
    except OSError:
        return False  # loadmat names the error
    if head.startswith(HDF5_SIGNATURE) or head[512:].startswith(HDF5_SIGNATURE):
        return True
    version = head[124:126]
    return len(head) >= MAT_HEADER_BYTES and head[126:128] in (b"IM", b"MI") and version in (b"\x00\x02", b"\x02\x00")


def read_quarc(folder: Path) -> FlightLog:
    """The seven files of a QUARC folder as one log in the twin's conventions.

    Args:
        folder: The folder of QUARC's To-Workspace MAT files (:data:`QUARC_FILES`: three angle
            files of (time, desired, measured) rows and four voltage files of (time, voltage)
            rows; a ``log-map.toml`` in it may name other files and variables).

    Returns:
        The log with ``source = "quarc"``: the rig's motors mapped onto the twin's rotors 1..4 and
        the yaw sign onto the twin's; the desired angles included.

    Raises:
        LogError: Not a folder, a file missing or unreadable, a bad ``log-map.toml``, or files
            of different lengths or sample times.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise LogError(f"{folder}: no such folder")
    names = read_map(folder)
    angles = [_load(folder, s, 3, names[s]) for s in ANGLE_SIGNALS]
    volts = [_load(folder, s, 2, names[s]) for s in VOLTAGE_SIGNALS]
    t = angles[0][:, 0]
    first = names[ANGLE_SIGNALS[0]][0]
    for signal, a in zip(ANGLE_SIGNALS + VOLTAGE_SIGNALS, angles + volts):
        if a.shape[0] != t.size:
            raise LogError(f"{folder.name}: {names[signal][0]} has {a.shape[0]} rows, {first} {t.size}")
        off = np.abs(a[:, 0] - t)
        if off.max() > TIME_TOLERANCE_S:
            k = int(off.argmax())
            raise LogError(
                f"{folder.name}: {names[signal][0]} is not aligned: t = {a[k, 0]:.6g} s in row {k + 1}, "
                f"{first} {t[k]:.6g} s"
            )
    sign = np.array([1.0, 1.0, YAW_SIGN])
    measured = np.column_stack([a[:, 2] for a in angles]) * sign
    desired = np.column_stack([a[:, 1] for a in angles]) * sign
    voltage = np.column_stack([v[:, 1] for v in volts])
    return FlightLog(folder, t.copy(), voltage, measured + 0.0, desired + 0.0, "quarc")  # + 0.0: no -0.0


def write_quarc(folder: Path, log: FlightLog, flag: str = "output") -> None:
    """A log in QUARC's layout (the inverse mapping of :func:`read_quarc`), e.g. a twin's run for tests.
    Each file is written whole through :mod:`hover_twin.files` (a temporary name, then renamed)."""
    from scipy.io import savemat

    if log.desired_deg is None:
        raise ValueError("write_quarc: QUARC's angle files hold the desired angles, and this log has none")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sign = np.array([1.0, 1.0, YAW_SIGN])
    tables = {s: np.column_stack([log.time_s, log.desired_deg[:, i] * sign[i], log.angles_deg[:, i] * sign[i]]) for i, s in enumerate(ANGLE_SIGNALS)}
    tables.update({s: np.column_stack([log.time_s, log.voltage_V[:, i]]) for i, s in enumerate(VOLTAGE_SIGNALS)})
    for s, table in tables.items():
        file, variable = default_names(s)
        with atomic_path(folder / file, flag) as tmp:  # appendmat=False: the temporary name has no .mat
            savemat(tmp, {variable: table}, do_compression=True, appendmat=False)


def rig_log_problem(config) -> str | None:
    """Why a run's rows cannot stand for a rig's QUARC log (its angles are encoder counts), or None."""
    if config.sensor.noise != 0:
        return f"a rig's log holds encoder counts, not a noisy quaternion's angles: set [sensor] noise = 0 (it is {config.sensor.noise:g})"
    if config.sensor.counts_per_rev <= 0:
        return "a rig's log holds encoder counts: set [sensor] counts_per_rev (e.g. 8192), not 0"
    return None


def rig_log(result) -> FlightLog:
    """A noise-free run as its rig would log it: the measured angles (the encoder readings the controller got)
    on the encoder grid exactly (count x 360/counts_per_rev, as QUARC computes them), the desired angles
    and the motor voltages after the amplifier."""
    problem = rig_log_problem(result.config)
    if problem is not None:
        raise ValueError(problem)
    step_deg = 360.0 / result.config.sensor.counts_per_rev
    counts = np.rint(result.euler_meas_deg / step_deg)  # the readings rebuilt from counts: only rounding off the grid
    measured = counts * step_deg + 0.0  # + 0.0: no -0.0
    return FlightLog(Path("."), result.time_s.copy(), result.voltage_V.copy(), measured, result.euler_des_deg.copy(), "quarc")
