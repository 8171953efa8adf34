"""Logs in (hover_twin.logs) and recorded references (scenario file, ``run --reference``).

A twin run is written as the twin's CSV and as a QUARC folder, once by :func:`hover_twin.logs.write_quarc`
and once by this test with ``scipy.io.savemat`` in QUARC's own layout (one MAT file per signal, time
first; back = rotor 1, left = rotor 2, front = rotor 3, right = rotor 4; roll and pitch as logged, yaw
negated), and every form reads back to the same log. Bad QUARC folders are refused in one line with
exit 2 by every command that reads one. The data are the twin's own (no file of the project's notes is read).
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.io import loadmat, savemat

from hover_twin.cli import main
from hover_twin.logs import QUARC_FILES, FlightLog, LogError, read_log, read_quarc, read_reference, write_quarc
from hover_twin.run_csv import write_csv
from hover_twin.params import ControllerParams, RunConfig, ScenarioParams, SensorParams
from hover_twin.reference import desired_euler, square_wave
from hover_twin.core.simulation import simulate

DT = 0.002
# QUARC's file stems in the twin's rotor order (the mapping written out here, not taken from hover_twin.logs)
QUARC_VOLTAGE_OF_ROTOR = ("Vb", "Vl", "Vf", "Vr")  # back = 1, left = 2, front = 3, right = 4


# --------------------------------------------------------------------------------------- helpers


def lqr_config(duration: float = 2.0) -> RunConfig:
    """Quanser's LQR, no noise; steps on pitch and yaw and a sine on roll, from a yawed start."""
    scenario = ScenarioParams(
        name="custom", track_axis="roll", amplitude_deg=4.0, frequency=3.0, step_deg=(0.0, 3.0, -8.0),
        initial_euler_deg=(2.0, -3.0, 15.0), duration=duration,
    )  # fmt: skip
    return RunConfig(controller=ControllerParams(name="lqr"), sensor=SensorParams(noise=0.0), scenario=scenario)


def read_csv_columns(path: Path, names) -> np.ndarray:
    with path.open() as f:
        rows = list(csv.reader(f))
    idx = [rows[0].index(n) for n in names]
    return np.array([[float(r[i]) for i in idx] for r in rows[1:]]).reshape(-1, len(names))


def savemat_quarc(folder: Path, t, volts, measured, desired) -> Path:
    """QUARC's layout, written independently of hover_twin.logs: [t, desired, measured] deg, [t, V]."""
    folder.mkdir(parents=True, exist_ok=True)
    sign = {"roll": 1.0, "pitch": 1.0, "yaw": -1.0}
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        table = np.column_stack([t, sign[axis] * desired[:, i], sign[axis] * measured[:, i]])
        savemat(folder / f"sample_data_{axis}.mat", {f"data_{axis}": table}, do_compression=True)
    for i, stem in enumerate(QUARC_VOLTAGE_OF_ROTOR):
        savemat(folder / f"sample_data_{stem}.mat", {f"data_{stem}": np.column_stack([t, volts[:, i]])}, do_compression=True)
    return folder


def copy_folder(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True)
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and captured.err.endswith("\n"), captured.err
    assert lines[0].startswith("hover-twin: error: "), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """(result, CSV path, QUARC folder by write_quarc, QUARC folder by savemat) of one 2 s LQR run."""
    base = tmp_path_factory.mktemp("logs")
    result = simulate(lqr_config())
    assert result.status.ok
    path = base / "run.csv"
    write_csv(result, path)
    log = read_log(path)
    ours = base / "quarc-write"
    write_quarc(ours, log)
    theirs = savemat_quarc(base / "quarc-savemat", log.time_s, log.voltage_V, log.angles_deg, log.desired_deg)
    return result, path, ours, theirs


# ------------------------------------------------------------------------------------ 1. logs in


def test_the_csv_reads_back_as_the_run(twin):
    result, path, _, _ = twin
    log = read_log(path)
    assert log.source == "csv" and log.n == result.n == 1000
    np.testing.assert_allclose(log.time_s, result.time_s, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(log.voltage_V, result.voltage_V, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(log.angles_deg, result.euler_meas_deg, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(log.desired_deg, result.euler_des_deg, rtol=1e-9, atol=1e-9)
    assert log.dt == pytest.approx(DT, rel=1e-9)
    # the run is not trivial: every angle moves, yaw and voltages away from zero
    assert np.ptp(log.angles_deg, axis=0).min() > 0.5 and np.abs(log.angles_deg[:, 2]).max() > 5.0
    assert np.ptp(log.voltage_V, axis=0).min() > 0.1


@pytest.mark.parametrize("writer", ["write_quarc", "savemat"])
def test_a_quarc_folder_reads_back_as_the_csv(twin, writer):
    _, path, ours, theirs = twin
    csv_log = read_log(path)
    q = read_log(ours if writer == "write_quarc" else theirs)
    assert isinstance(q, FlightLog) and q.source == "quarc" and q.n == csv_log.n
    np.testing.assert_array_equal(q.time_s, csv_log.time_s)
    np.testing.assert_array_equal(q.voltage_V, csv_log.voltage_V)
    np.testing.assert_array_equal(q.angles_deg, csv_log.angles_deg)
    np.testing.assert_array_equal(q.desired_deg, csv_log.desired_deg)
    assert read_reference(ours if writer == "write_quarc" else theirs).desired_deg is not None


def test_write_quarc_writes_quarcs_layout(twin):
    """What write_quarc puts in the files, read with scipy alone: the mapping and the yaw sign."""
    _, path, ours, _ = twin
    log = read_log(path)
    assert sorted(f.name for f in ours.iterdir()) == sorted(QUARC_FILES)
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        a = loadmat(ours / f"sample_data_{axis}.mat")[f"data_{axis}"]
        sign = -1.0 if axis == "yaw" else 1.0
        assert a.shape == (log.n, 3) and a.dtype == np.float64
        np.testing.assert_array_equal(a[:, 0], log.time_s)
        np.testing.assert_array_equal(a[:, 1], sign * log.desired_deg[:, i])
        np.testing.assert_array_equal(a[:, 2], sign * log.angles_deg[:, i])
    for i, stem in enumerate(QUARC_VOLTAGE_OF_ROTOR):
        a = loadmat(ours / f"sample_data_{stem}.mat")[f"data_{stem}"]
        assert a.shape == (log.n, 2)
        np.testing.assert_array_equal(a[:, 1], log.voltage_V[:, i])


# ------------------------------------------------------------------------------------ 2. refusals


def _missing(folder):
    (folder / "sample_data_Vf.mat").unlink()


def _shifted(folder):
    a = loadmat(folder / "sample_data_pitch.mat")["data_pitch"]
    a[:, 0] += 0.001
    savemat(folder / "sample_data_pitch.mat", {"data_pitch": a})


def _shape(folder):
    a = loadmat(folder / "sample_data_roll.mat")["data_roll"]
    savemat(folder / "sample_data_roll.mat", {"data_roll": a[:, [0, 2]]})


def _name(folder):
    a = loadmat(folder / "sample_data_yaw.mat")["data_yaw"]
    savemat(folder / "sample_data_yaw.mat", {"yaw": a})


def _nan(folder):
    a = loadmat(folder / "sample_data_Vl.mat")["data_Vl"]
    a[300, 1] = np.nan
    savemat(folder / "sample_data_Vl.mat", {"data_Vl": a})


def _not_mat(folder):
    (folder / "sample_data_pitch.mat").write_text("time,pitch\n0,1\n")


def _short_not_mat(folder):
    (folder / "sample_data_yaw.mat").write_bytes(b"time,yaw\n0,1\n0.002,1\n")  # < 128 bytes: scipy's IndexError


def _mat_v73(folder):
    """MATLAB's -v7.3 header (version 0x0200, then HDF5 at 512), as scipy would meet it."""
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 .".ljust(116)
    header = text + b"\x00" * 8 + b"\x00\x02" + b"IM"
    (folder / "sample_data_roll.mat").write_bytes(header.ljust(512, b"\x00") + b"\x89HDF\r\n\x1a\n" + b"\x00" * 600)


def _complex(folder):
    a = loadmat(folder / "sample_data_Vb.mat")["data_Vb"]
    savemat(folder / "sample_data_Vb.mat", {"data_Vb": a + 0.5j})


def _short_file(folder):
    a = loadmat(folder / "sample_data_Vr.mat")["data_Vr"]
    savemat(folder / "sample_data_Vr.mat", {"data_Vr": a[:-10]})


BAD_FOLDERS = {
    "missing file": (_missing, "missing sample_data_Vf.mat"),
    "misaligned times": (_shifted, "sample_data_pitch.mat is not aligned"),
    "wrong shape": (_shape, "data_roll is float64 of shape (1000, 2)"),
    "wrong variable": (_name, "no variable data_yaw (found yaw)"),
    "non-finite": (_nan, "data_Vl is not finite in row 301"),
    "not a MAT file": (_not_mat, "sample_data_pitch.mat: not a readable MAT file"),
    "fewer rows": (_short_file, "sample_data_Vr.mat has 990 rows"),
    "short non-MAT file": (_short_not_mat, "sample_data_yaw.mat: not a readable MAT file (only 21 bytes)"),
    "MAT v7.3": (_mat_v73, "sample_data_roll.mat: a MAT v7.3 (HDF5) file, which the twin does not read: save it with -v7"),
    "complex data": (_complex, "sample_data_Vb.mat: data_Vb is complex (complex128), expected real numbers"),
    "empty folder": (lambda folder: [f.unlink() for f in folder.iterdir()], "not a QUARC log: missing sample_data_roll.mat"),
    "no such path": (lambda folder: None, "no such"),
}
COMMANDS = {
    "identify": lambda p: ["identify", str(p)],
    "compare": lambda p: ["compare", str(p)],
    "run --reference": lambda p: ["run", "--reference", str(p)],
}


@pytest.fixture(scope="module")
def bad_folders(twin, tmp_path_factory):
    base = tmp_path_factory.mktemp("bad")
    out = {}
    for kind, (edit, _) in BAD_FOLDERS.items():
        if kind == "no such path":
            out[kind] = base / "nowhere"
            continue
        folder = copy_folder(twin[3], base / kind.replace(" ", "-"))
        edit(folder)
        out[kind] = folder
    return out


@pytest.mark.parametrize("kind", list(BAD_FOLDERS))
def test_read_log_refuses_a_bad_quarc_folder(bad_folders, kind):
    with pytest.raises(LogError) as exc:
        read_log(bad_folders[kind]) if kind != "no such path" else read_quarc(bad_folders[kind])
    message = str(exc.value)
    assert "\n" not in message and BAD_FOLDERS[kind][1] in message, message


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("kind", list(BAD_FOLDERS))
def test_every_command_refuses_a_bad_quarc_folder_in_one_line(bad_folders, capsys, tmp_path, monkeypatch, kind, command):
    monkeypatch.chdir(tmp_path)  # nothing may be written anywhere
    assert main(COMMANDS[command](bad_folders[kind])) == 2
    line = one_error_line(capsys)
    assert BAD_FOLDERS[kind][1] in line, line
    assert list(tmp_path.iterdir()) == []


def test_a_reference_folder_changed_after_a_run_is_read_again(twin, tmp_path):
    """The reference cache sees a file removed from a folder (it once keyed on the newest file only)."""
    from hover_twin.reference import reference_table

    folder = copy_folder(twin[3], tmp_path / "ref")
    t, des = reference_table(folder)
    assert t.shape == (1000,) and des.shape == (1000, 3)
    (folder / "sample_data_Vf.mat").unlink()  # not the newest file
    with pytest.raises(LogError, match="missing sample_data_Vf.mat"):
        reference_table(folder)


# ----------------------------------------------------------------------------------- 3. references

REF_DT = 0.01  # the reference is sampled slower than the control: the run interpolates


def reference_csv(path: Path, seconds: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Steps on roll and pitch, a ramp on yaw, at 100 Hz: (t, (n, 3) deg)."""
    t = np.arange(int(round(seconds / REF_DT))) * REF_DT
    des = np.column_stack([np.where(t >= 0.5, 5.0, 0.0), np.where(t >= 1.0, -4.0, 2.0), 20.0 * t - 6.0])
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "roll_des_deg", "pitch_des_deg", "yaw_des_deg"])
        w.writerows([[repr(float(a)) for a in (ti, *di)] for ti, di in zip(t, des)])
    return t, des


def interpolated(t_ref, des, t) -> np.ndarray:
    return np.column_stack([np.interp(t, t_ref, des[:, i]) for i in range(3)])


def test_run_on_a_reference_csv_lasts_as_long_as_it_and_tracks_it(tmp_path, capsys):
    ref, out = tmp_path / "ref.csv", tmp_path / "run.csv"
    t_ref, des = reference_csv(ref)
    assert main(["run", "--reference", str(ref), "--csv", str(out)]) == 0
    assert "file, 1.5 s" in capsys.readouterr().out
    table = read_csv_columns(out, ("time_s", "roll_des_deg", "pitch_des_deg", "yaw_des_deg"))
    assert table.shape[0] == 750  # 1.5 s at 500 Hz
    np.testing.assert_allclose(table[:, 0], np.arange(750) * DT, rtol=1e-9, atol=1e-12)
    expected = interpolated(t_ref, des, table[:, 0])
    np.testing.assert_allclose(table[:, 1:], expected, rtol=0, atol=1e-7)  # the CSV's 10 digits
    # the interpolation is seen: 0.496 s lies 60 % of the way from the sample at 0.49 s (0) to 0.50 s (5)
    assert table[248, 0] == pytest.approx(0.496) and table[248, 1] == pytest.approx(3.0, abs=1e-7)


def test_reference_desired_angles_of_the_result(tmp_path):
    from hover_twin.config import build_config

    ref = tmp_path / "ref.csv"
    t_ref, des = reference_csv(ref)
    config = build_config({"scenario": {"name": "file", "reference": str(ref)}})
    assert config.scenario.duration == pytest.approx(1.5) and config.n_periods == 750
    result = simulate(config)
    np.testing.assert_allclose(result.euler_des_deg, interpolated(t_ref, des, result.time_s), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.degrees(desired_euler(config.scenario, result.time_s)), result.euler_des_deg, atol=1e-9)


def test_a_shorter_duration_works_a_longer_one_is_refused(tmp_path, capsys):
    ref, out = tmp_path / "ref.csv", tmp_path / "run.csv"
    t_ref, des = reference_csv(ref)
    assert main(["run", "--reference", str(ref), "--duration", "1.0", "--csv", str(out)]) == 0
    capsys.readouterr()
    table = read_csv_columns(out, ("time_s", "roll_des_deg", "pitch_des_deg", "yaw_des_deg"))
    assert table.shape[0] == 500
    np.testing.assert_allclose(table[:, 1:], interpolated(t_ref, des, table[:, 0]), rtol=0, atol=1e-7)
    out.unlink()
    assert main(["run", "--reference", str(ref), "--duration", "2.0", "--csv", str(out)]) == 2
    line = one_error_line(capsys)
    assert "scenario.duration" in line and "longer than the reference" in line and "1.5" in line, line
    assert not out.exists()


def test_a_quarc_folder_as_reference_uses_its_desired_angles_yaw_negated(twin, tmp_path, capsys):
    _, _, _, folder = twin
    out = tmp_path / "run.csv"
    assert main(["run", "--reference", str(folder), "--duration", "1.0", "--csv", str(out)]) == 0
    capsys.readouterr()
    table = read_csv_columns(out, ("time_s", "roll_des_deg", "pitch_des_deg", "yaw_des_deg"))
    assert table.shape[0] == 500
    # the folder's own numbers, read with scipy alone: Quanser's yaw is minus the twin's
    quarc = [loadmat(folder / f"sample_data_{a}.mat")[f"data_{a}"][:500] for a in ("roll", "pitch", "yaw")]
    expected = np.column_stack([quarc[0][:, 1], quarc[1][:, 1], -quarc[2][:, 1]])
    assert np.abs(expected[:, 2]).max() > 5.0  # yaw's sign is seen
    np.testing.assert_allclose(table[:, 1:], expected, rtol=0, atol=1e-7)


@pytest.mark.parametrize(
    "scenario, words",
    [
        ({"name": "file"}, "a file scenario needs reference = PATH"),
        ({"name": "pitch", "reference": "REF"}, "only for scenario.name = \"file\", not 'pitch'"),
        ({"name": "square", "reference": "REF"}, "only for scenario.name = \"file\", not 'square'"),
    ],
    ids=["file without reference", "reference with pitch", "reference with square"],
)
def test_a_reference_needs_the_file_scenario_and_back(tmp_path, capsys, scenario, words):
    ref = tmp_path / "ref.csv"
    reference_csv(ref)
    lines = ["[scenario]"] + [f'{k} = "{str(ref) if v == "REF" else v}"' for k, v in scenario.items()]
    toml = tmp_path / "run.toml"
    toml.write_text("\n".join(lines) + "\n")
    assert main(["run", "--config", str(toml)]) == 2
    line = one_error_line(capsys)
    assert "scenario.reference" in line and words in line, line


def test_reference_with_another_scenario_on_the_command_line_is_refused(tmp_path, capsys):
    ref = tmp_path / "ref.csv"
    reference_csv(ref)
    assert main(["run", "--reference", str(ref), "--scenario", "pitch"]) == 2
    assert "--reference" in one_error_line(capsys)


def test_a_bad_reference_csv_is_refused_in_one_line(tmp_path, capsys):
    ref = tmp_path / "ref.csv"
    ref.write_text("time_s,roll_des_deg,pitch_des_deg\n0,0,0\n0.01,0,0\n")
    assert main(["run", "--reference", str(ref)]) == 2
    assert "missing column yaw_des_deg" in one_error_line(capsys)
    ref.write_text("time_s,roll_des_deg,pitch_des_deg,yaw_des_deg\n0,0,0,0\n0.01,0,nan,0\n")
    assert main(["run", "--reference", str(ref)]) == 2
    assert "pitch_des_deg is not finite" in one_error_line(capsys)


# ---------------------------------------------------------------------------------- square waves


def square_by_hand(amplitude, period, phase, t):
    """-A before the delay; then +A over the first half of each period, -A over the second."""
    out = np.empty_like(t)
    for k, tk in enumerate(t):
        if tk < phase:
            out[k] = -amplitude
        else:
            cycles = (tk - phase) / period
            out[k] = amplitude if cycles - np.floor(cycles) < 0.5 else -amplitude
    return out


def test_square_scenario_desired_angles_are_square_waves():
    amplitude, period, phase = (4.0, 3.0, -5.0), (0.4, 0.6, 1.0), (0.1, 0.25, 0.5)
    scenario = ScenarioParams.preset(
        "square", duration=1.5, square_amplitude_deg=amplitude, square_period_s=period, square_phase_s=phase
    )
    result = simulate(dataclasses.replace(RunConfig(), scenario=scenario, sensor=SensorParams(noise=0.0)))
    t, des = result.time_s, result.euler_des_deg
    # a few instants by hand (roll: period 0.4 s after 0.1 s; pitch: 0.6 s after 0.25 s; yaw: 1 s after 0.5 s)
    by_hand = {
        0.05: (-4, -3, 5), 0.2: (4, -3, 5), 0.32: (-4, 3, 5), 0.52: (4, 3, -5),
        0.71: (-4, -3, -5), 1.12: (-4, 3, 5), 1.4: (4, -3, 5),
    }  # fmt: skip
    for tk, expected in by_hand.items():
        k = int(round(tk / DT))
        np.testing.assert_allclose(des[k], expected, atol=1e-9, err_msg=f"t = {tk}")
    # every instant away from a switch (the switch instants are left to rounding)
    for i in range(3):
        local = np.mod(t - phase[i], period[i])
        edge = np.minimum.reduce([np.abs(t - phase[i]), local, np.abs(local - 0.5 * period[i]), period[i] - local])
        away = edge > 1e-6
        np.testing.assert_allclose(des[away, i], square_by_hand(amplitude[i], period[i], phase[i], t[away]), atol=1e-9)
        np.testing.assert_array_equal(
            square_wave(amplitude[i], period[i], phase[i], t[away]), square_by_hand(amplitude[i], period[i], phase[i], t[away])
        )
    # the default square scenario: Quanser's first switches, pitch at 5 s and roll at 6.25 s
    default = ScenarioParams.preset("square")
    at = np.array([0.0, 4.99, 5.01, 6.24, 6.26, 10.01, 12.49, 12.51, 20.01])
    got = np.degrees(desired_euler(default, at))
    np.testing.assert_allclose(got[:, 0], [-4, -4, -4, -4, 4, 4, 4, -4, 4], atol=1e-12)
    np.testing.assert_allclose(got[:, 1], [-4, -4, 4, 4, 4, -4, -4, -4, -4], atol=1e-12)
    np.testing.assert_allclose(got[:, 2], [-5, -5, -5, -5, -5, -5, -5, -5, 5], atol=1e-12)


# ------------------------------------------------------- 4. bad input to identify, compare, run --reference


def write_reference(path: Path, rows, header=("time_s", "roll_des_deg", "pitch_des_deg", "yaw_des_deg"), bom=False) -> Path:
    text = ",".join(header) + "\n" + "".join(",".join(repr(float(v)) for v in row) + "\n" for row in rows)
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return path


def only(folder: Path, *names: str) -> None:
    """Nothing but these files in the folder (a refusal writes nothing)."""
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)


def test_compare_checks_the_figure_format_before_it_writes_anything(twin, tmp_path, capsys):
    report = tmp_path / "report.md"
    report.write_text("precious\n")
    assert main(["compare", str(twin[3]), "--out", str(report), "--figure", str(tmp_path / "x.txt")]) == 2
    line = one_error_line(capsys)
    assert "--figure" in line and "x.txt" in line and "not a figure format" in line and ".png" in line, line
    assert report.read_text() == "precious\n"
    only(tmp_path, "report.md")


def test_compare_refuses_two_outputs_on_one_path(twin, tmp_path, capsys):
    path = tmp_path / "same.png"
    assert main(["compare", str(twin[3]), "--figure", str(path), "--rrd", str(path)]) == 2
    assert "--rrd" in one_error_line(capsys)
    only(tmp_path)


def test_identify_until_past_the_logs_end_is_an_error_and_writes_nothing(twin, tmp_path, capsys):
    out = tmp_path / "fitted.toml"
    out.write_text("precious\n")
    assert main(["identify", str(twin[3]), "--until", "50", "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert "--until: 50 s is past the log's end (2 s)" in line, line
    assert out.read_text() == "precious\n"


def test_compare_horizon_past_the_logs_end_is_an_error(twin, tmp_path, capsys):
    assert main(["compare", str(twin[3]), "--horizons", "0.1,50", "--out", str(tmp_path / "r.md")]) == 2
    line = one_error_line(capsys)
    assert "--horizons: 50 s is longer than the log after its 0.2 s lead-in (1.8 s)" in line, line
    only(tmp_path)
    assert main(["compare", str(twin[3]), "--horizons", "1.8"]) == 0  # the longest horizon that fits: one window
    assert "| 1.8 | 1 |" in capsys.readouterr().out


def test_a_comparison_over_a_twin_that_ended_early_fails_and_says_so(twin, tmp_path, capsys):
    """A twin 1000 times too strong diverges in 0.03 s: no RMS over its few rows as if it were the whole log."""
    config = tmp_path / "strong.toml"
    config.write_text("[plant]\nthrust_coef = 3.9e-3\n")
    report = tmp_path / "r.md"
    assert main(["compare", str(twin[3]), "--config", str(config), "--controller", "lqr", "--out", str(report)]) == 3
    line = one_error_line(capsys)
    assert "the twin's replay ended early (diverged at 0.026 s of the log's 2 s" in line and "nothing compared" in line, line
    only(tmp_path, "strong.toml")


def test_a_reference_csv_with_a_byte_order_mark_is_read(tmp_path, capsys):
    t = np.arange(50) * REF_DT
    plain = write_reference(tmp_path / "plain.csv", np.column_stack([t, 3 * np.sin(t), np.zeros(50), t]))
    marked = write_reference(tmp_path / "marked.csv", np.column_stack([t, 3 * np.sin(t), np.zeros(50), t]), bom=True)
    assert marked.read_bytes()[:3] == b"\xef\xbb\xbf"
    for path in (plain, marked):
        log = read_reference(path)
        np.testing.assert_array_equal(log.time_s, t)
    assert main(["run", "--reference", str(marked), "--csv", str(tmp_path / "run.csv")]) == 0
    assert capsys.readouterr().err == ""


def test_a_one_row_reference_is_refused_as_a_one_row_quarc_file_is(tmp_path, capsys):
    ref = write_reference(tmp_path / "one.csv", [[0.0, 1.0, 2.0, 3.0]])
    assert main(["run", "--reference", str(ref), "--csv", str(tmp_path / "run.csv")]) == 2
    assert "one.csv: one data row, expected at least two" in one_error_line(capsys)
    ref = write_reference(tmp_path / "none.csv", [])
    assert main(["run", "--reference", str(ref)]) == 2
    assert "none.csv: no data rows, expected at least two" in one_error_line(capsys)
    only(tmp_path, "one.csv", "none.csv")


def test_a_reference_without_end_is_refused_up_front(tmp_path, capsys):
    ref = write_reference(tmp_path / "long.csv", [[0.0, 0.0, 0.0, 0.0], [1e300, 1.0, 0.0, 0.0]])
    assert main(["run", "--reference", str(ref), "--csv", str(tmp_path / "run.csv")]) == 2
    line = one_error_line(capsys)
    assert "long.csv lasts 2e+300 s, longer than the longest run (1e+06 s)" in line, line
    only(tmp_path, "long.csv")
    # its start is a run like any other
    assert main(["run", "--reference", str(ref), "--duration", "0.1", "--csv", str(tmp_path / "run.csv")]) == 0
    capsys.readouterr()
    assert read_csv_columns(tmp_path / "run.csv", ("time_s",)).shape == (50, 1)


def test_a_reference_beyond_the_tilt_limit_is_refused_as_such_a_start_is(tmp_path, capsys):
    rows = [[0.0, 0.0, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0], [1.0, 500.0, 0.0, 0.0], [1.5, 0.0, 0.0, 0.0]]
    ref = write_reference(tmp_path / "flip.csv", rows)
    assert main(["run", "--reference", str(ref), "--csv", str(tmp_path / "run.csv")]) == 2
    line = one_error_line(capsys)
    # between the samples at 0.5 s (0 deg) and 1 s (500 deg) the desired roll passes 180 deg (at 0.68 s)
    assert "scenario.reference: flip.csv asks for a tilt of 180.00 deg at 0.68 s, beyond plant.tilt_limit_deg = 37.5" in line, line
    only(tmp_path, "flip.csv")
    assert main(["run", "--reference", str(ref), "--duration", "0.6"]) == 2  # only the run's part counts: its last period
    assert "asks for a tilt of 98.00 deg at 0.598 s" in one_error_line(capsys)
    # before the flip, or without a limit, it runs; a reference up to the limit too
    assert main(["run", "--reference", str(ref), "--duration", "0.5"]) == 0
    assert main(["run", "--reference", str(ref), "--ideal", "--duration", "0.2"]) == 0
    write_reference(ref, [[0.0, 0.0, 0.0, 0.0], [0.5, 37.0, 0.0, 0.0], [0.6, 0.0, 26.0, 0.0]])
    assert main(["run", "--reference", str(ref)]) == 0


@pytest.mark.parametrize("start", [5.0, -3.0])
def test_a_reference_that_does_not_start_at_0_is_run_from_its_first_sample_and_said(tmp_path, capsys, start):
    t = start + np.arange(30) * REF_DT
    des = np.column_stack([np.where(t >= start + 0.1, 4.0, 0.0), np.zeros(30), np.zeros(30)])
    ref = write_reference(tmp_path / "late.csv", np.column_stack([t, des]))
    out = tmp_path / "run.csv"
    assert main(["run", "--reference", str(ref), "--csv", str(out)]) == 0
    err = capsys.readouterr().err
    assert err == f"hover-twin: note: late.csv starts at {start:g} s; the run's t = 0 is its first sample\n", err
    table = read_csv_columns(out, ("time_s", "roll_des_deg"))
    assert table.shape[0] == 150 and table[0, 0] == 0.0
    np.testing.assert_allclose(table[:, 1], np.interp(table[:, 0], t - start, des[:, 0]), atol=1e-7)


# ------------------------------------------- 5. any folder or reference: a run, or one line and nothing written

from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

ODD_VALUES = (0.0, -0.0, 1e300, -1e300, np.inf, -np.inf, np.nan, 37.5, 500.0, -89.9)
# odd steps: none, backwards, without end, not a number; odd starts: later, before 0, far away
ODD_STEPS, ODD_STARTS = (0.01, 0.0, -0.01, 1e300, np.nan), (0.3, -2.0, 1e300)


def values(draw, n: int, low: float, high: float) -> np.ndarray:
    """n numbers in [low, high], now and then with odd ones among them (non-finite, huge, beyond the tilt stop)."""
    out = np.array(draw(st.lists(st.floats(low, high), min_size=n, max_size=n)), dtype=float)
    if n and draw(st.integers(0, 12)) == 0:
        out[draw(st.integers(0, n - 1))] = draw(st.sampled_from(ODD_VALUES))
    return out


@st.composite
def sampled_times(draw, n):
    """Times from 0 at the control period mostly; else an odd start or step, or one sample off the grid."""
    odd = draw(st.integers(0, 5))
    start = draw(st.sampled_from(ODD_STARTS)) if odd == 1 else 0.0
    step = draw(st.sampled_from(ODD_STEPS)) if odd == 2 else DT
    t = start + np.arange(n) * step
    if n > 2 and odd == 3:
        t[draw(st.integers(0, n - 1))] += draw(st.sampled_from((1e-4, -1.0, np.nan)))
    return t


@st.composite
def reference_texts(draw):
    """A reference CSV's bytes: columns shuffled or missing, cells odd or not numbers, a byte-order mark."""
    n = draw(st.integers(0, 12))
    columns = ["time_s", "roll_des_deg", "pitch_des_deg", "yaw_des_deg"] + draw(st.sampled_from(([], ["V1"], ["note"])))
    if draw(st.integers(0, 15)) == 0:
        columns.remove(draw(st.sampled_from(columns[:4])))
    columns = draw(st.permutations(columns))
    t = draw(sampled_times(n))
    table = {c: (t if c == "time_s" else values(draw, n, -30.0, 30.0)) for c in columns}
    rows = []
    for k in range(n):
        cells = {c: repr(float(table[c][k])) for c in columns}
        if draw(st.integers(0, 200)) == 0:
            cells[draw(st.sampled_from(columns))] = draw(st.sampled_from(("", "abc", "1,5")))
        rows.append(",".join(cells[c] for c in columns))
    text = "\n".join([",".join(columns), *rows]) + "\n"
    return (b"\xef\xbb\xbf" if draw(st.booleans()) else b"") + text.encode()


DTYPES = (np.float64, np.float64, np.float32, np.int16, np.complex128, np.bool_)


@st.composite
def quarc_folders(draw):
    """{file name: array or raw bytes} of a QUARC folder: shapes, dtypes, values and times drawn."""
    n = draw(st.integers(0, 40))
    t = draw(sampled_times(n))
    files = {}
    for stem in ("roll", "pitch", "yaw", "Vb", "Vl", "Vf", "Vr"):
        columns = 3 if stem in ("roll", "pitch", "yaw") else 2
        low, high = (-20.0, 20.0) if columns == 3 else (0.0, 30.0)
        table = np.column_stack([t] + [values(draw, n, low, high) for _ in range(columns - 1)])
        odd = draw(st.integers(0, 60))
        if odd == 0:
            files[stem] = draw(st.sampled_from((b"", b"time,x\n0,1\n", b"MATLAB 5.0 MAT-file" + bytes(200))))
            continue
        if odd == 1:
            table = table[:, :-1]  # a column short
        elif odd == 2:
            table = table[: max(n - 1, 0)]  # a row short
        elif odd == 3:
            table = table.ravel()  # one dimension
        dtype = draw(st.sampled_from(DTYPES)) if draw(st.integers(0, 20)) == 0 else np.float64
        with np.errstate(invalid="ignore", over="ignore"):
            files[stem] = table.astype(dtype)
    return files


def outputs_finite(path: Path) -> bool:
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return table.shape[0] > 0 and bool(np.isfinite(table).all())


def check_outcome(code: int, capsys, folder: Path, inputs: tuple[str, ...], written: str | None) -> None:
    """Exit 0 with finite outputs (at most notes on stderr), or exit 2 with one line and nothing written."""
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    event(f"exit {code}" + (f": {lines[-1][19:][:70]}" if code and lines else ""))
    if code == 0:
        assert all(line.startswith("hover-twin: note: ") for line in lines), captured.err
        if written is not None:
            assert outputs_finite(folder / written)
        else:
            assert not any(word in captured.out for word in (" nan", " inf", "nan ", "inf "))
        return
    assert code == 2, (code, captured.err)
    assert len(lines) == 1 and lines[0].startswith("hover-twin: error: ") and "Traceback" not in captured.err, captured.err
    only(folder, *inputs)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(reference_texts(), st.sampled_from((None, "0.1")))
def test_any_reference_csv_runs_or_is_refused_in_one_line(tmp_path_factory, capsys, text, duration):
    folder = tmp_path_factory.mktemp("ref")  # a new path every example: the reference cache keys on path and stamp
    (folder / "ref.csv").write_bytes(text)
    args = ["run", "--reference", str(folder / "ref.csv"), "--csv", str(folder / "run.csv")]
    code = main(args + (["--duration", duration] if duration else []))
    check_outcome(code, capsys, folder, ("ref.csv",), "run.csv")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(quarc_folders(), st.sampled_from(("run", "compare")))
def test_any_quarc_folder_runs_or_compares_or_is_refused_in_one_line(tmp_path_factory, capsys, files, command):
    base = tmp_path_factory.mktemp("quarc")
    folder = base / "log"
    folder.mkdir()
    for stem, content in files.items():
        path = folder / f"sample_data_{stem}.mat"
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            savemat(path, {f"data_{stem}": content})
    if command == "run":
        code = main(["run", "--reference", str(folder), "--csv", str(base / "run.csv")])
        check_outcome(code, capsys, base, ("log",), "run.csv")
    else:
        code = main(["compare", str(folder), "--horizons", "0.02"])
        check_outcome(code, capsys, base, ("log",), None)


# ------------------------------------------- QUARC's To-File orientation and other file names


def test_the_to_file_orientation_reads_as_the_to_workspace_one(twin, tmp_path):
    """QUARC's and Simulink's To-File blocks write the table transposed: time in the first row."""
    _, _, ours, _ = twin
    transposed = tmp_path / "to-file"
    transposed.mkdir()
    for f in ours.iterdir():
        key = f"data_{f.stem.removeprefix('sample_data_')}"
        table = loadmat(f)[key]
        savemat(transposed / f.name, {key: table.T.copy()}, do_compression=True)
        assert loadmat(transposed / f.name)[key].shape[0] in (2, 3)
    a, b = read_quarc(ours), read_quarc(transposed)
    for field in ("time_s", "voltage_V", "angles_deg", "desired_deg"):
        np.testing.assert_array_equal(getattr(b, field), getattr(a, field))


def renamed_folder(src: Path, dst: Path, renames: dict[str, tuple[str, str]]) -> Path:
    """A copy of a QUARC folder whose signals in ``renames`` live in other files under other variables."""
    dst.mkdir()
    for f in src.iterdir():
        signal = f.stem.removeprefix("sample_data_")
        table = loadmat(f)[f"data_{signal}"]
        file, variable = renames.get(signal, (f.name, f"data_{signal}"))
        savemat(dst / file, {variable: table}, do_compression=True)
    return dst


def test_a_log_map_names_other_files_and_variables(twin, tmp_path, capsys):
    _, _, ours, _ = twin
    renames = {"roll": ("hover_roll.mat", "roll"), "Vf": ("untitled.mat", "ans"), "yaw": ("sample_data_yaw.mat", "yaw")}
    folder = renamed_folder(ours, tmp_path / "renamed", renames)
    with pytest.raises(LogError, match="missing sample_data_roll.mat"):
        read_quarc(folder)
    (folder / "log-map.toml").write_text(
        '[roll]\nfile = "hover_roll.mat"\nvariable = "roll"\n[Vf]\nfile = "untitled.mat"\nvariable = "ans"\n[yaw]\nvariable = "yaw"\n'
    )
    a, b = read_quarc(ours), read_quarc(folder)
    for field in ("time_s", "voltage_V", "angles_deg", "desired_deg"):
        np.testing.assert_array_equal(getattr(b, field), getattr(a, field))
    # a map that swaps two motors is obeyed (so it is what the reader reads, not a fallback)
    (folder / "log-map.toml").write_text(
        '[roll]\nfile = "hover_roll.mat"\nvariable = "roll"\n[Vf]\nfile = "sample_data_Vb.mat"\nvariable = "data_Vb"\n'
        '[Vb]\nfile = "untitled.mat"\nvariable = "ans"\n[yaw]\nvariable = "yaw"\n'
    )
    swapped = read_quarc(folder)
    np.testing.assert_array_equal(swapped.voltage_V[:, [2, 1, 0, 3]], a.voltage_V)
    assert main(["compare", str(folder), "--out", str(tmp_path / "report.md")]) == 0
    capsys.readouterr()


BAD_MAPS = {
    "unknown signal": ('[Vx]\nfile = "a.mat"\n', "unknown signal [Vx]"),
    "unknown key": ('[roll]\nname = "a.mat"\n', "[roll] unknown key name"),
    "a folder in the name": ('[roll]\nfile = "../roll.mat"\n', "[roll] file must be a non-empty name of a file in the folder"),
    "not a table": ('roll = "a.mat"\n', "roll must be a table"),
    "not TOML": ("[roll\n", "log-map.toml: not readable TOML"),
    "a mapped file missing": ('[pitch]\nfile = "p.mat"\n', "missing p.mat (expected p.mat for pitch, as log-map.toml says)"),
}


@pytest.mark.parametrize("kind", list(BAD_MAPS))
def test_a_bad_log_map_is_one_line_and_exit_2(twin, tmp_path, capsys, kind):
    folder = copy_folder(twin[2], tmp_path / "log")
    (folder / "log-map.toml").write_text(BAD_MAPS[kind][0])
    with pytest.raises(LogError) as exc:
        read_quarc(folder)
    assert BAD_MAPS[kind][1] in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
    assert main(["compare", str(folder)]) == 2
    assert BAD_MAPS[kind][1] in one_error_line(capsys)


def test_a_mat_v73_file_is_refused_in_one_line(twin, tmp_path, capsys):
    """scipy reads MAT v4 to v7; a v7.3 file (HDF5, its header says version 0x0200) is named as such."""
    folder = copy_folder(twin[2], tmp_path / "log")
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 .".ljust(116, b" ")
    (folder / "sample_data_pitch.mat").write_bytes(header + b"\0" * 8 + b"\x00\x02" + b"IM" + b"\0" * 512)
    assert main(["identify", str(folder)]) == 2
    assert "sample_data_pitch.mat: a MAT v7.3 (HDF5) file" in one_error_line(capsys)


# ------------------------------------------------------- run --quarc-out: a run as a rig's log

SAMPLE_CONFIG = Path(__file__).resolve().parents[1] / "scripts" / "rig" / "sample-twin.toml"
SAMPLE_LOG = SAMPLE_CONFIG.parent / "sample-twin-log"


def test_quarc_out_reads_back_bit_for_bit(tmp_path, capsys):
    """--quarc-out's folder, read by the QUARC reader, is the run: its time, voltages and desired angles
    bit for bit, its measured angles on the encoder grid within rounding of the run's readings."""
    from hover_twin.config import load_config

    folder = tmp_path / "log"
    args = ["run", "--config", str(SAMPLE_CONFIG), "--duration", "2", "--quarc-out", str(folder), "--csv", str(tmp_path / "run.csv")]
    assert main(args) == 0
    capsys.readouterr()
    assert sorted(f.name for f in folder.iterdir()) == sorted(QUARC_FILES)
    config = load_config(SAMPLE_CONFIG, {"scenario": {"duration": 2.0}})
    result = simulate(config)
    log = read_quarc(folder)
    np.testing.assert_array_equal(log.time_s, result.time_s)
    np.testing.assert_array_equal(log.voltage_V, result.voltage_V)
    np.testing.assert_array_equal(log.desired_deg, result.euler_des_deg)
    step = 360.0 / 8192
    counts = log.angles_deg / step
    np.testing.assert_array_equal(counts, np.rint(counts))  # on the grid exactly, as QUARC computes count x 360/8192
    np.testing.assert_allclose(log.angles_deg, result.euler_meas_deg, rtol=0, atol=1e-9)
    assert np.ptp(counts, axis=0).min() > 20  # the run moves on every axis
    # Quanser's names and yaw sign in the files, read with scipy alone
    np.testing.assert_array_equal(loadmat(folder / "sample_data_Vf.mat")["data_Vf"][:, 1], result.voltage_V[:, 2])
    np.testing.assert_array_equal(loadmat(folder / "sample_data_Vl.mat")["data_Vl"][:, 1], result.voltage_V[:, 1])
    np.testing.assert_array_equal(loadmat(folder / "sample_data_yaw.mat")["data_yaw"][:, 1], -result.euler_des_deg[:, 2])
    # the same run's CSV (written to 10 significant digits) holds the same log
    csv_log = read_log(tmp_path / "run.csv")
    np.testing.assert_allclose(csv_log.voltage_V, log.voltage_V, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(csv_log.desired_deg, log.desired_deg, rtol=1e-9, atol=1e-9)


def test_the_repositorys_sample_log_is_what_quarc_out_writes(tmp_path, capsys):
    """scripts/rig/sample-twin-log is regenerated by the command its config names."""
    assert main(["run", "--config", str(SAMPLE_CONFIG), "--quarc-out", str(tmp_path / "log")]) == 0
    capsys.readouterr()
    written, shipped = read_quarc(tmp_path / "log"), read_quarc(SAMPLE_LOG)
    for field in ("time_s", "voltage_V", "angles_deg", "desired_deg"):
        np.testing.assert_array_equal(getattr(shipped, field), getattr(written, field))
    assert shipped.n == 5000 and sum(f.stat().st_size for f in SAMPLE_LOG.iterdir()) < 400_000


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--config", "NOISY"], "--quarc-out: a rig's log holds encoder counts, not a noisy quaternion's angles: set [sensor] noise = 0"),
        (["--ideal"], "--quarc-out: a rig's log holds encoder counts: set [sensor] counts_per_rev"),
        (["--config", "UNQUANTISED"], "--quarc-out: a rig's log holds encoder counts: set [sensor] counts_per_rev"),
        (["--config", "QUIET", "--quarc-out-is-a-file"], "is not a folder"),
    ],
)
def test_quarc_out_refuses_what_a_rig_cannot_log(tmp_path, capsys, monkeypatch, extra, words):
    monkeypatch.chdir(tmp_path)
    configs = {"NOISY": "[sensor]\nnoise = 0.05\n", "UNQUANTISED": "[sensor]\nnoise = 0.0\ncounts_per_rev = 0\n", "QUIET": "[sensor]\nnoise = 0.0\n"}
    for name, text in configs.items():
        (tmp_path / f"{name}.toml").write_text(text)
    target = tmp_path / "out"
    if "--quarc-out-is-a-file" in extra:
        target.write_text("keep")
        extra = [e for e in extra if e != "--quarc-out-is-a-file"]
    extra = [str(tmp_path / f"{e}.toml") if e in configs else e for e in extra]
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["run", "--duration", "1", *extra, "--quarc-out", str(target)]) == 2
    assert words in one_error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    if target.is_file():
        assert target.read_text() == "keep"
