"""The hover-twin command: defaults, outputs, exit codes, one-line errors, interrupts."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hover_twin.cli import main
from hover_twin.run_csv import CSV_COLUMNS

ROOT = Path(__file__).resolve().parent.parent


def run_cli(*args, cwd=None, timeout=120):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "hover_twin", *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout)


def test_default_run_prints_the_summary(capsys):
    assert main(["run", "--duration", "5"]) == 0
    out = capsys.readouterr().out
    assert "scenario" in out and "pitch, 5 s, initial (10, 10, 10) deg" in out
    assert "completed" in out and "max error angle" in out


def test_no_arguments_runs_the_paper_pitch_scenario_for_20_s():
    proc = run_cli("run")
    assert proc.returncode == 0, proc.stderr
    assert "pitch, 20 s, initial (10, 10, 10) deg, seed 0" in proc.stdout
    assert proc.stderr == ""


def test_csv_has_the_documented_columns_and_one_row_per_period(tmp_path):
    path = tmp_path / "run.csv"
    assert main(["run", "--duration", "2", "--csv", str(path), "--scenario", "roll-experiment"]) == 0
    with path.open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0][: len(CSV_COLUMNS)]) == CSV_COLUMNS
    assert len(rows) - 1 == 1000
    data = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(data[:, 0], np.arange(1000) * 0.002, atol=1e-12)
    assert data[:, 11:15].min() >= 2.0 - 1e-9  # V >= V_b
    assert not list(tmp_path.glob("*.part"))


def test_ideal_flag_and_overrides(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scenario]\nduration = 30.0\n[sensor]\nseed = 4\n')
    assert main(["run", "--config", str(cfg), "--duration", "1", "--seed", "7", "--ideal", "--initial-euler", "1", "2", "3"]) == 0
    out = capsys.readouterr().out
    assert "1 s, initial (1, 2, 3) deg, seed 7" in out


BAD_ARGS = [
    (["run", "--duration", "-1"], "scenario.duration"),
    (["run", "--duration", "nan"], "--duration"),
    (["run", "--duration", "abc"], "--duration"),
    (["run", "--scenario", "loop"], "--scenario"),
    (["run", "--initial-euler", "40", "0", "0"], "beyond plant.tilt_limit_deg"),
    (["run", "--initial-euler", "1", "2"], "--initial-euler"),
    (["run", "--seed", "-3"], "--seed"),
    (["run", "--config", "/nonexistent/c.toml"], "no such file"),
    (["run", "--csv", "/nonexistent/dir/out.csv"], "folder does not exist"),
    (["run", "--frobnicate"], "unrecognized arguments"),
    (["fly"], "invalid choice"),
    (["run", "--duration", "1e300"], "scenario.duration: 1e+300 s is longer than the longest run, 1e+06 s"),
    (["serve", "--bind", ""], "--bind: expected HOST:PORT, got an empty address"),
    (["serve", "--bind", "  "], "--bind: expected HOST:PORT, got an empty address"),
    (["drive", "--server", ""], "--server: expected HOST:PORT, got an empty address"),
]


@pytest.mark.parametrize("args,words", BAD_ARGS, ids=[" ".join(a) for a, _ in BAD_ARGS])
def test_bad_input_gives_exit_2_and_one_line(args, words, capsys):
    assert main(args) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("hover-twin: error: ") and words in lines[0]
    assert captured.out == ""


def test_bad_config_in_a_subprocess_has_no_traceback(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[plant]\ninertia = [1, 2]\n")
    out = tmp_path / "out.csv"
    proc = run_cli("run", "--config", str(cfg), "--csv", str(out))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "plant.inertia" in proc.stderr
    assert not out.exists()


def test_bad_input_overwrites_nothing(tmp_path):
    out = tmp_path / "keep.csv"
    out.write_text("precious\n")
    assert main(["run", "--csv", str(out), "--duration", "0"]) == 2
    assert out.read_text() == "precious\n"


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into read-only folders")
def test_read_only_output_folder(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        assert main(["run", "--csv", str(folder / "x.csv")]) == 2
    finally:
        folder.chmod(0o700)


def test_read_only_output_folder_is_detected_for_root_too(tmp_path, monkeypatch, capsys):
    import hover_twin.files as files

    monkeypatch.setattr(files.os, "access", lambda path, mode: False)
    assert main(["run", "--csv", str(tmp_path / "x.csv")]) == 2
    assert "not writable" in capsys.readouterr().err


def test_missing_and_corrupt_model_files(tmp_path, capsys):
    assert main(["run", "--model", str(tmp_path / "none.xml")]) == 2
    assert "model file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='hover'>")
    assert main(["run", "--model", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hover-twin: error: ") and "bad.xml" in err and err.count("\n") == 1
    other = tmp_path / "other.xml"
    other.write_text("<mujoco><worldbody><body name='x'><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")
    assert main(["run", "--model", str(other)]) == 2
    assert "no body named 'hover'" in capsys.readouterr().err


def test_diverging_run_exits_3_and_keeps_its_rows(tmp_path):
    cfg = tmp_path / "unstable.toml"
    # far too large a gain with no voltage limit: the frame spins up until |omega| > 50 rad/s
    cfg.write_text("[gains]\nk = [300.0, 300.0, 300.0]\n[actuator]\nmax_voltage = inf\n[plant]\ntilt_limit_deg = inf\n")
    out = tmp_path / "run.csv"
    proc = run_cli("run", "--config", str(cfg), "--csv", str(out))
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "diverged" in proc.stdout and "rad/s exceeds 50 rad/s" in proc.stdout
    rows = out.read_text().splitlines()
    assert 1 < len(rows) < 10001
    assert all(len(r.split(",")) == len(CSV_COLUMNS) for r in rows)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_keeps_complete_csv_rows_and_exits_130(tmp_path, sig):
    out = tmp_path / "long.csv"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "hover_twin", "run", "--duration", "3000", "--csv", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    deadline = time.monotonic() + 60
    part = None
    while time.monotonic() < deadline:  # wait until the run is writing rows
        parts = list(tmp_path.glob(".long.csv.*.part"))
        if parts and parts[0].stat().st_size > 100_000:
            part = parts[0]
            break
        time.sleep(0.1)
    assert part is not None, "the run did not start writing"
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stdout
    assert "Traceback" not in stderr
    lines = out.read_text().splitlines()
    assert lines[0].split(",")[: len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    data = np.array([line.split(",") for line in lines[1:]], dtype=float)
    assert data.shape[0] > 100 and data.shape[1] == len(CSV_COLUMNS)
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.002, atol=1e-9)  # complete, consecutive rows
    assert not list(tmp_path.glob("*.part"))


def test_a_model_in_another_layout_is_refused(tmp_path, capsys):
    text = (ROOT / "models" / "hover.xml").read_text()
    # the spin servos declared before the thrust actuators: ctrl would go to the wrong motors
    start, end = text.index('    <general name="spin1"'), text.index("  </actuator>")
    spin = text[start:end]
    reordered = text.replace(spin, "").replace("  <actuator>\n", "  <actuator>\n" + spin)
    bad = tmp_path / "reordered.xml"
    bad.write_text(reordered)
    assert main(["run", "--model", str(bad)]) == 2
    assert "not laid out as models/hover.xml" in capsys.readouterr().err
    extra = tmp_path / "extra.xml"
    extra.write_text(text.replace("  </actuator>", '    <motor name="extra" joint="pivot" gear="1 0 0"/>\n  </actuator>'))
    assert main(["run", "--model", str(extra)]) == 2
    assert "not laid out" in capsys.readouterr().err
    assert main(["run", "--model", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["hostname", "model.txt"])
def test_a_model_file_mujoco_has_no_decoder_for_writes_nothing(tmp_path, name):
    """Refused in one line, and MuJoCo's own log (MUJOCO_LOG.TXT in the working folder) not written."""
    model = tmp_path / "in" / name
    model.parent.mkdir()
    model.write_text("myhost\n")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    proc = run_cli("run", "--model", str(model), cwd=cwd)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("hover-twin: error: --model:"), proc.stderr
    assert list(cwd.iterdir()) == [] and proc.stdout == ""


def _mapped(pid: int, name: str) -> bool:
    try:
        return name in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see how far the start-up got")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("library", ["_multiarray_umath", "mujoco", "llvmlite"])
def test_a_signal_during_start_up_is_interrupted_and_exit_130(tmp_path, sig, library):
    """The heavy imports and the compile-cache load take most of a second: a signal while a
    library is being loaded (seen in /proc/PID/maps, a sign of progress, not a time) ends the
    command like any interrupt, in one line, with no traceback."""
    script = Path(sys.executable).with_name("hover-twin")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "hover_twin"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([*command, "run", "--duration", "600"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60
        while proc.poll() is None and not _mapped(proc.pid, library) and time.monotonic() < deadline:
            time.sleep(0.001)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stdout + stderr, stderr
    assert list(tmp_path.iterdir()) == []


START_UP_SPAWNS = """
import sys
spawned = []
sys.addaudithook(lambda event, args: spawned.append(args[1]) if event == "subprocess.Popen" else None)
sys.argv = ["hover-twin", "run", "--duration", "0.002"]
from hover_twin.cli import entry_point
try:
    entry_point()
finally:
    print("SPAWNED", spawned, file=sys.stderr)
"""


def test_the_start_up_runs_no_child_process():
    """MuJoCo's import looked for an OpenGL context, and glfw's version check ran `python -c` (its
    print into a pipe was the BrokenPipeError traceback from "<string>", line 36, of a SIGINT then)."""
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    env["PYTHONPATH"] = str(ROOT)
    proc = subprocess.run([sys.executable, "-c", START_UP_SPAWNS], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.splitlines()[-1] == "SPAWNED []", proc.stderr


def _children(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []


@pytest.mark.skipif(not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists(), reason="needs /proc children")
def test_sigint_at_moments_of_the_start_up_with_the_output_pipe_closed_is_never_a_traceback(tmp_path):
    """A bounded loop over moments of the start-up (a child process appearing, numpy, MuJoCo and
    llvmlite being loaded, and a little after): SIGINT, the reader of standard output gone at once
    (a shell pipeline interrupted), and every time exit 130 without a traceback."""
    script = Path(sys.executable).with_name("hover-twin")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "hover_twin"]
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    env["PYTHONPATH"] = str(ROOT)
    moments = [("child", 0.0), ("_multiarray_umath", 0.0), ("mujoco", 0.0), ("mujoco", 0.03), ("mujoco", 0.1), ("llvmlite", 0.0), ("llvmlite", 0.2)]
    for stage, delay in moments:
        proc = subprocess.Popen([*command, "run", "--duration", "600"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path)
        try:
            deadline = time.monotonic() + 60
            while proc.poll() is None and time.monotonic() < deadline:
                if (stage == "child" and (_children(proc.pid) or _mapped(proc.pid, "llvmlite"))) or (stage != "child" and _mapped(proc.pid, stage)):
                    break
                time.sleep(0.001)
            time.sleep(delay)
            proc.send_signal(signal.SIGINT)
            proc.stdout.close()
            stderr = proc.stderr.read().decode()  # to its end: a child of the command writes here too
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        assert proc.returncode == 130 and "Traceback" not in stderr, (stage, delay, stderr)
    assert list(tmp_path.iterdir()) == []


def test_a_short_runs_summary_says_which_figures_it_has_no_data_for():
    """A run that ends before 4 s has no tail figures: the summary says so instead of printing nan."""
    from hover_twin.cli.run import format_summary
    from hover_twin.params import RunConfig, ScenarioParams
    from hover_twin.core.simulation import simulate

    text = format_summary(simulate(RunConfig(scenario=ScenarioParams.preset("roll", duration=2.0))))
    assert "nan" not in text
    assert text.count("- (the run ends before 4 s)") == 2 and "- (the run ends before 10 s)" in text
    assert "- (not within 2 deg to the end)" in text
    full = format_summary(simulate(RunConfig()))
    assert "the run ends" not in full and "not within" not in full


def test_the_readmes_quick_start_commands_parse():
    """Every hover-twin command of the README's quick start is one the command line accepts as written
    (tests/test_docs.py runs them)."""
    import re
    import shlex

    from hover_twin.cli import build_parser

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"## Quick start\n.*?```bash\n(.*?)```", readme, re.S).group(1)
    commands = [line.split("#")[0].strip().removesuffix("&").strip() for line in block.splitlines() if line.strip()]
    commands = [c for c in commands if c.startswith("hover-twin ")]
    assert len(commands) >= 6
    parser = build_parser()
    for command in commands:
        args = parser.parse_args(shlex.split(command)[1:])
        assert callable(args.func), command
