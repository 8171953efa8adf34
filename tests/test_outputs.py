"""Output paths taken for what they are (file, symlink, FIFO, device, -), failed writes as one line
and exit 3 with nothing destroyed, and no hang after a signal or a full disk. Real files, pipes
and size limits; no mocks."""

import os
import resource
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hover_twin.run_csv import CSV_COLUMNS

ROOT = Path(__file__).resolve().parent.parent


def hover(*args, limit_bytes=None, **kwargs):
    """hover-twin in a subprocess; ``limit_bytes`` caps the size of any file it writes (a full disk)."""

    def cap():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the cap fails with EFBIG instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    env = kwargs.pop("env", None) or {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "hover_twin", *args],
        env=env,
        preexec_fn=cap if limit_bytes is not None else None,
        **{"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, **kwargs},
    )


def wait_blocked_on_fifo(proc, timeout=60.0) -> None:
    """Until a thread of ``proc`` waits for a FIFO's other end (the kernel's wait_for_partner)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, "the process ended before it blocked"
        for task in Path(f"/proc/{proc.pid}/task").iterdir():
            try:
                if (task / "wchan").read_text().strip() == "wait_for_partner":
                    return
            except OSError:
                pass
        time.sleep(0.05)
    raise AssertionError("never blocked on the FIFO")


def finish(proc, timeout=120):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, (out or b"").decode(), (err or b"").decode()


def test_a_symlink_stays_a_link_and_its_target_gets_the_rows(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    code, out, err = finish(hover("run", "--duration", "1", "--csv", str(link)))
    assert code == 0, err
    assert link.is_symlink() and os.readlink(link) == str(target)
    lines = target.read_text().splitlines()
    assert lines[0].split(",") == list(CSV_COLUMNS) and len(lines) == 501
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.csv", "real.csv"]  # no temporary left


def test_a_fifo_gets_every_row_and_stays_a_fifo(tmp_path):
    fifo = tmp_path / "rows.fifo"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    code, out, err = finish(hover("run", "--duration", "2", "--csv", str(fifo)))
    reader.join(timeout=30)
    assert code == 0, err
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    lines = got[0].splitlines()
    assert lines[0].split(",") == list(CSV_COLUMNS) and len(lines) == 1001
    assert [p.name for p in tmp_path.iterdir()] == ["rows.fifo"]


def test_a_character_device_is_written_not_replaced():
    code, out, err = finish(hover("run", "--duration", "1", "--csv", "/dev/null"))
    assert code == 0, err
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_csv_to_stdout_with_the_summary_on_stderr():
    code, out, err = finish(hover("run", "--duration", "1", "--csv", "-"))
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].split(",") == list(CSV_COLUMNS) and len(lines) == 501
    assert "max error angle" in err and "max error angle" not in out


def test_csv_to_a_pipe_that_closes_early_ends_quietly():
    head = subprocess.Popen(["head", "-n", "3"], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    proc = hover("run", "--duration", "60", "--csv", "-", stdout=head.stdin)
    head.stdin.close()
    first = head.stdout.read().decode().splitlines()
    head.wait(timeout=30)
    code, _, err = finish(proc)
    assert len(first) == 3 and first[0].startswith("time_s,")
    assert code in (0, 130) and "Traceback" not in err, err


@pytest.mark.parametrize("existing", [False, True])
def test_a_full_disk_during_the_run_is_one_line_exit_3_and_destroys_nothing(tmp_path, existing):
    out = tmp_path / "run.csv"
    if existing:
        out.write_text("an earlier result\n")
    code, stdout, err = finish(hover("run", "--duration", "20", "--csv", str(out), limit_bytes=200_000))
    assert code == 3, err
    lines = [line for line in err.splitlines() if line]
    assert lines == [f"hover-twin: error: --csv {out}: File too large"], err
    assert "status" in stdout and "output error" in stdout
    assert [p.name for p in tmp_path.iterdir()] == (["run.csv"] if existing else [])
    if existing:
        assert out.read_text() == "an earlier result\n"


def test_sigterm_while_a_fifo_output_has_no_reader_ends_within_5_s(tmp_path):
    """Opening a FIFO with no reader blocks inside the OS; the signal still ends the process."""
    fifo = tmp_path / "nobody.fifo"
    os.mkfifo(fifo)
    proc = hover("run", "--duration", "5", "--csv", str(fifo))
    wait_blocked_on_fifo(proc)
    start = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    code, _, err = finish(proc, timeout=20)
    assert time.monotonic() - start < 5.0
    assert code == 130 and "Traceback" not in err
    assert [p.name for p in tmp_path.iterdir()] == ["nobody.fifo"]


def _verify_rrd(path) -> bool:
    from hover_twin.recording.transport import rerun_binary

    return subprocess.run([rerun_binary(), "rrd", "verify", str(path)], capture_output=True).returncode == 0


def test_an_rrd_fifo_gets_a_whole_recording_and_an_rrd_symlink_stays_a_link(tmp_path):
    fifo = tmp_path / "live.rrd"
    os.mkfifo(fifo)
    got = tmp_path / "copy.rrd"
    reader = subprocess.Popen(["sh", "-c", f"cat '{fifo}' > '{got}'"])
    code, _, err = finish(hover("run", "--duration", "2", "--rrd", str(fifo)))
    reader.wait(timeout=30)
    assert code == 0, err
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and _verify_rrd(got)
    real = tmp_path / "real.rrd"
    link = tmp_path / "link.rrd"
    link.symlink_to(real)
    code, _, err = finish(hover("run", "--duration", "2", "--rrd", str(link)))
    assert code == 0, err
    assert link.is_symlink() and _verify_rrd(real)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.rrd", "link.rrd", "live.rrd", "real.rrd"]


def test_a_full_disk_under_an_rrd_is_one_line_exit_3_and_keeps_the_old_file(tmp_path):
    out = tmp_path / "run.rrd"
    out.write_text("an earlier recording\n")
    start = time.monotonic()
    code, stdout, err = finish(hover("run", "--duration", "20", "--rrd", str(out), limit_bytes=300_000))
    assert time.monotonic() - start < 30
    assert code == 3, err
    assert f"hover-twin: error: --rrd {out}: File too large" in err.splitlines()
    assert out.read_text() == "an earlier recording\n"
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]


def test_sigterm_while_the_rrd_sink_is_blocked_ends_within_5_s(tmp_path):
    """An .rrd FIFO nobody reads: Rerun's sink blocks inside native code, where Python cannot
    deliver a signal; the exit deadline still ends the process."""
    fifo = tmp_path / "stuck.rrd"
    os.mkfifo(fifo)
    csv = tmp_path / "rows.csv"
    proc = hover("run", "--duration", "30", "--rrd", str(fifo), "--csv", str(csv))
    wait_blocked_on_fifo(proc)
    time.sleep(1.0)  # the run goes on into the recording's close
    start = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    code, _, err = finish(proc, timeout=20)
    assert time.monotonic() - start < 5.0
    assert code == 130, err
    assert [p.name for p in tmp_path.iterdir()] == ["stuck.rrd"]  # no temporary CSV left behind


def test_a_full_disk_during_a_sweep_keeps_the_last_good_part_and_resume_continues(tmp_path):
    out = tmp_path / "grid.csv"
    args = ("sweep", "--ics", "grid", "--angles", "5,10,15", "--scenario", "pitch", "--duration", "1",
            "--batch-size", "5", "--workers", "1", "--out", str(out))  # fmt: skip
    code, stdout, err = finish(hover(*args, limit_bytes=4_000))
    assert code == 3, err
    part = tmp_path / "grid.csv.part"
    assert f"hover-twin: error: --out {part}: File too large" in err.splitlines()
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["grid.csv.part"]
    kept = part.read_text().splitlines()
    assert 1 < len(kept) < 28 and (len(kept) - 1) % 5 == 0  # whole batches of rows only
    code, stdout, err = finish(hover(*args, "--resume"))
    assert code == 0, err
    assert f"({len(kept) - 1} from the earlier output)" in stdout
    lines = out.read_text().splitlines()
    assert len(lines) == 28 and lines[1 : len(kept)] == kept[1:]


def test_sweep_rows_to_stdout_and_to_a_fifo(tmp_path):
    code, out, err = finish(hover("sweep", "--angles", "5,10", "--scenario", "pitch", "--duration", "1", "--out", "-"))
    assert code == 0, err
    rows = out.splitlines()
    assert rows[0].startswith('"run","scenario","controller"') and len(rows) == 3
    assert "sweep: 2 of 2 runs" in err and "sweep:" not in out
    fifo = tmp_path / "rows"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    code, _, err = finish(hover("sweep", "--angles", "5,10", "--scenario", "pitch", "--duration", "1", "--out", str(fifo)))
    reader.join(timeout=30)
    assert code == 0, err
    assert len(got[0].splitlines()) == 3 and stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert [p.name for p in tmp_path.iterdir()] == ["rows"]


def test_a_compile_cache_that_cannot_be_written_costs_only_the_cache(tmp_path):
    """The first run after an install compiles and writes numba's cache: on a full disk the run
    still completes (uncached), without numba's traceback."""
    cache = tmp_path / "cache"
    proc = hover("run", "--duration", "0.2", limit_bytes=4_000, env={**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(cache)})
    code, out, err = finish(proc, timeout=300)
    assert code == 0, err
    assert "status                                      completed" in out and "Traceback" not in err


def test_a_cache_folder_that_cannot_be_made_compiles_into_a_folder_of_the_run(tmp_path):
    """Not into __pycache__ beside the sources (numba's fallback), where the digest of the
    sources would not protect the cache from running old code after an edit."""
    package = ROOT / "hover_twin"
    before = set(package.rglob("*.nbi"))
    proc = hover("run", "--duration", "0.2", env={**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": "/proc/hover-twin-cache"})
    code, out, err = finish(proc, timeout=300)
    assert code == 0, err
    assert "status                                      completed" in out
    assert set(package.rglob("*.nbi")) == before


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_csv_device_that_is_full_from_the_first_write_is_one_line_and_exit_3(capsys):
    from hover_twin.cli import main

    assert main(["run", "--duration", "1", "--csv", "/dev/full"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err, err
