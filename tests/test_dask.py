"""Sweeps on a Dask cluster: a real LocalCluster of two worker processes, a real killed worker, a real
killed scheduler; rows equal to the local sweep's, refusals, interrupts and --resume."""

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import distributed  # in the test extra: a missing one is a failure, not 8 silent skips

from hover_twin.config import build_config
from hover_twin.sweep import Progress, SweepRequest, SweepSettings, execute, part_path, plan, read_rows, run_sweep
from hover_twin.sweep.dask_runner import CONNECT_TIMEOUT_S, ClusterRefused, VersionRefused, connect

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def same_rows(a: list[dict], b: list[dict]) -> bool:
    """Equal run for run, value for value, NaN equal to NaN."""

    def same(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))

    a, b = sorted(a, key=lambda r: r["run"]), sorted(b, key=lambda r: r["run"])
    return len(a) == len(b) and all(ra.keys() == rb.keys() and all(same(ra[k], rb[k]) for k in ra) for ra, rb in zip(a, b))


def short(duration=1.0):
    return build_config({"scenario": {"duration": duration}})


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0") as c:
        yield c


@pytest.fixture
def client(cluster):
    """A client of the test's own (to look at and poke the workers), the cluster back to two workers."""
    with distributed.Client(cluster.scheduler_address, set_as_default=False) as c:
        c.wait_for_workers(2, timeout=30)
        yield c


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sweep_cmd(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "hover_twin", "sweep", "--ics", "grid", "--scenario", "pitch", "--duration", "4",
            "--batch-size", "5", "--out", str(out), *extra]  # fmt: skip


def wait_for(path: Path, proc: subprocess.Popen, limit: float = 60.0) -> None:
    deadline = time.monotonic() + limit
    while not path.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, proc.communicate()


# ------------------------------------------------------------------------------------------- rows


def test_rows_equal_the_local_sweep_bit_for_bit(cluster, client, tmp_path):
    specs = plan(SweepRequest(short(1.0), SweepSettings(samples=2, thrust_coef=0.2, inertia=0.1), angles=(5, 15, 25)))
    local = execute(specs, workers=1)
    with connect(cluster.scheduler_address) as sweep:
        assert len(sweep.check_workers()) == 2
        bar = Progress(sum(s.config.n_periods for s in specs), len(specs), False)
        with distributed.get_task_stream(client=sweep.client) as stream:
            for per_worker, batch in ((4, 128), (1, 128), (2, 1)):  # 8 units, 2 units, one run per unit
                remote = sweep.execute(specs, max_batch=batch, units_per_worker=per_worker, progress=bar if per_worker == 4 else None)
                assert same_rows(remote, local) and sorted(r["run"] for r in remote) == list(range(len(specs)))
                if per_worker == 4:
                    assert bar.runs_done == len(specs) and bar.done == bar.total  # progress counts finished runs
    assert len({t["worker"] for t in stream.data}) == 2  # both workers ran units
    # the whole sweep: the same file as the local sweep's
    out_local, out_dask = tmp_path / "local.parquet", tmp_path / "dask.parquet"
    run_sweep(short(1.0), SweepSettings(), angles=(5, 10), out=out_local, workers=1)
    outcome = run_sweep(short(1.0), SweepSettings(), angles=(5, 10), out=out_dask, scheduler=cluster.scheduler_address)
    assert not outcome.interrupted and not outcome.lost
    assert same_rows(read_rows(out_dask), read_rows(out_local)) and not part_path(out_dask).exists()


def kill_a_worker_as_a_unit_starts(client, killed: list, after: int = 0) -> threading.Thread:
    """A thread that SIGKILLs the process of a worker as soon as a unit starts there (after ``after``
    units have started anywhere), and notes (worker, key) in ``killed``."""
    pids = client.run(os.getpid)

    def watch():
        seen: dict[str, set] = {}
        started_any: set = set()
        deadline = time.monotonic() + 30
        while not killed and time.monotonic() < deadline:
            running = client.run(lambda dask_worker: sorted(str(ts.key) for ts in dask_worker.state.executing))
            for worker, keys in running.items():
                started = [k for k in keys if k.startswith("hover-twin-unit") and k not in seen.get(worker, set())]
                if started and worker in seen and len(started_any) >= after:  # a unit that has just started there
                    os.kill(pids[worker], signal.SIGKILL)
                    killed.append((worker, started[0]))
                    return
                started_any.update(started)
                seen[worker] = set(keys)
            time.sleep(0.02)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_a_killed_worker_loses_no_row_and_duplicates_none(cluster, client):
    specs = plan(SweepRequest(short(10.0), SweepSettings(samples=2, thrust_coef=0.1), angles=(5, 10, 15, 20, 25)))  # 20 runs, ~0.4 s a unit
    local = execute(specs, workers=1)
    killed: list[tuple[str, str]] = []
    rows_seen: list[int] = []
    with connect(cluster.scheduler_address) as sweep:
        killer = kill_a_worker_as_a_unit_starts(client, killed)
        rows = sweep.execute(specs, max_batch=5, units_per_worker=2, on_rows=lambda unit: rows_seen.extend(r["run"] for r in unit))
    killer.join(5)
    assert killed, "no worker was killed"
    worker, key = killed[0]
    assert worker not in client.scheduler_info(n_workers=-1)["workers"]  # that process is gone (the nanny starts another)
    assert sorted(rows_seen) == list(range(len(specs)))  # every run once: none lost, none twice
    assert same_rows(rows, local)


def test_a_unit_that_keeps_losing_its_worker_ends_the_sweep_keeping_rows(tmp_path):
    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):  # the first loss is one too many
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0") as c:
            with distributed.Client(c.scheduler_address, set_as_default=False) as client:
                client.wait_for_workers(1, timeout=30)
                killed: list = []
                killer = kill_a_worker_as_a_unit_starts(client, killed, after=1)
                out = tmp_path / "s.parquet"
                outcome = run_sweep(short(10.0), SweepSettings(samples=2), angles=(5, 10, 15, 20, 25), out=out, max_batch=5, scheduler=c.scheduler_address)
                killer.join(5)
    assert killed and outcome.interrupted and outcome.lost.startswith(f"workers lost: {c.scheduler_address}: the unit of runs ")
    assert "lost its worker too often" in outcome.lost and "\n" not in outcome.lost
    # the rows that came back before the loss are kept; on a loaded machine the first unit's rows
    # may die with the worker before the client fetched them, and then there is no .part at all
    kept = read_rows(part_path(out)) if part_path(out).exists() else []
    assert len(kept) < 20 and len({r["run"] for r in kept}) == len(kept) and not out.exists()
    assert len(kept) % 5 == 0  # whole units only


# ------------------------------------------------------------------------------------ refusals


def test_a_worker_with_other_versions_is_refused_naming_both(cluster, client):
    import mujoco

    import hover_twin

    other = sorted(client.scheduler_info(n_workers=-1)["workers"])[1]

    def set_versions(mujoco_version, hover_version):
        import mujoco as m

        import hover_twin as h

        m.__version__, h.__version__ = mujoco_version, hover_version

    real = (mujoco.__version__, hover_twin.__version__)
    try:
        client.run(set_versions, "0.0.1", real[1], workers=[other])
        with pytest.raises(VersionRefused) as err:
            connect(cluster.scheduler_address)
        text = str(err.value)
        assert "\n" not in text and text.startswith("scheduler: worker " + other)
        assert "mujoco 0.0.1" in text and f"mujoco {real[0]}" in text and "hover_twin" not in text
        client.run(set_versions, real[0], "9.9.9", workers=[other])
        with pytest.raises(VersionRefused, match=rf"hover_twin 9\.9\.9 \(source \w+\), this machine hover_twin {re.escape(real[1])} \(source \w+\)"):
            connect(cluster.scheduler_address)
        # a worker that changes (or joins) after the check refuses its first unit
        client.run(set_versions, *real, workers=[other])
        specs = plan(SweepRequest(short(1.0), SweepSettings(), angles=(5, 10, 15, 20)))
        with connect(cluster.scheduler_address) as sweep:
            client.run(set_versions, "0.0.2", real[1], workers=[other])
            with pytest.raises(VersionRefused, match="mujoco 0.0.2"):
                sweep.execute(specs, max_batch=1)
    finally:
        client.run(set_versions, *real)
    with connect(cluster.scheduler_address) as sweep:  # and all is well again
        assert len(sweep.check_workers()) == 2


def test_a_worker_on_another_cpu_is_named_and_its_rows_said_to_agree_to_rounding_only(cluster, client, tmp_path):
    """Bit identity holds on one machine and build: numba compiles for the host CPU, libm and
    OpenBLAS pick code paths per CPU. Same versions on another CPU: not refused, said in one line."""
    from hover_twin.sweep import dask_runner

    other = sorted(client.scheduler_info(n_workers=-1)["workers"])[1]

    def set_cpu(name):
        from hover_twin.sweep import dask_runner as d

        if name is None:
            d.cpu_model = d._real_cpu_model
        else:
            d._real_cpu_model = getattr(d, "_real_cpu_model", d.cpu_model)
            d.cpu_model = lambda: name

    mine = dask_runner.cpu_model()
    try:
        client.run(set_cpu, "Another CPU 9000 (zen9)", workers=[other])
        with connect(cluster.scheduler_address) as sweep:
            note = sweep.note
        assert "\n" not in note and "Another CPU 9000 (zen9)" in note and mine in note and "rounding only" in note
        out = tmp_path / "s.csv"
        proc = subprocess.run([sys.executable, "-m", "hover_twin", "sweep", "--angles", "5", "--scenario", "pitch", "--duration", "0.5",
                               "--out", str(out), "--scheduler", cluster.scheduler_address], env=ENV, capture_output=True, text=True, timeout=120)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert proc.stderr.strip().startswith("hover-twin: note: workers on another CPU") and proc.stderr.count("\n") == 1, proc.stderr
        # with other versions too, the refusal names the CPUs as well
        theirs = {**dask_runner.versions(), "numba": "0.0.1", "cpu": "Another CPU 9000 (zen9)"}
        text = dask_runner.mismatch("tcp://w:1", theirs, dask_runner.versions())
        assert "numba 0.0.1, cpu Another CPU 9000 (zen9), this machine numba" in text and f"cpu {mine}: refused" in text
    finally:
        client.run(set_cpu, None, workers=[other])
    with connect(cluster.scheduler_address) as sweep:
        assert sweep.note == ""


def test_an_unreachable_scheduler_is_one_line_exit_2_within_10_s(tmp_path):
    """Within 10 s on an idle machine: the start-up of a process that imports what the sweep
    imports (measured just before, so that a loaded machine does not fail the test) plus at most
    the connect timeout and a margin."""
    start = time.monotonic()
    subprocess.run([sys.executable, "-c", "import hover_twin.cli, hover_twin.sweep.dask_runner, distributed"], env=ENV, check=True, timeout=120)
    startup_s = time.monotonic() - start
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "hover_twin", "sweep", "--duration", "1", "--angles", "5", "--scheduler", f"tcp://127.0.0.1:{free_port()}",
         "--out", str(tmp_path / "s.parquet")],  # fmt: skip
        cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert time.monotonic() - start < max(10.0, startup_s + CONNECT_TIMEOUT_S + 2.0)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("hover-twin: error: --scheduler: cannot reach tcp://127.0.0.1:")
    assert not list(tmp_path.iterdir())  # nothing written
    with pytest.raises(ClusterRefused, match="expected tcp://HOST:PORT"):
        connect("tcp://127.0.0.1:notaport")
    # a port that accepts connections and never answers
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        t0 = time.monotonic()
        with pytest.raises(ClusterRefused, match="cannot reach"):
            connect(f"tcp://127.0.0.1:{silent.getsockname()[1]}", timeout=2)
        assert time.monotonic() - t0 < 10


def test_a_scheduler_without_workers_is_refused():
    with distributed.LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address=":0") as empty:
        with pytest.raises(ClusterRefused, match="no worker at .* after 1 s"):
            connect(empty.scheduler_address, worker_wait=1)


# ------------------------------------------------------------------------- lost, interrupted, resumed


def test_a_lost_scheduler_exits_3_keeps_rows_and_resume_continues(cluster, client, tmp_path):
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        scheduler = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address", ":0",
             "--scheduler-file", str(sched_file)],  # fmt: skip
            env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        procs.append(scheduler)
        wait_for(sched_file, scheduler)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-dashboard", "--no-nanny",
             "--death-timeout", "5"],  # fmt: skip
            env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        ))  # fmt: skip
        out = tmp_path / "grid.parquet"
        sweep = subprocess.Popen(sweep_cmd(out, "--scheduler", address), cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(sweep)
        wait_for(part_path(out), sweep)
        scheduler.kill()
        t0 = time.monotonic()
        stdout, stderr = sweep.communicate(timeout=30)
        assert time.monotonic() - t0 < 10
        assert sweep.returncode == 3, stderr
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"hover-twin: scheduler lost: {address}") and "--resume" in lines[0], stderr
        kept = read_rows(part_path(out))
        assert 5 <= len(kept) < 125 and not out.exists()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
    # --resume on another cluster finishes the rest
    proc = subprocess.run(sweep_cmd(out, "--resume", "--scheduler", cluster.scheduler_address), cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f"({len(kept)} from the earlier output)" in proc.stdout
    rows = read_rows(out)
    assert [r["run"] for r in rows] == list(range(125))
    by_run = {r["run"]: r for r in rows}
    assert same_rows([by_run[r["run"]] for r in kept], kept)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_keeps_every_finished_row_exits_130_and_resume_continues_locally(cluster, client, tmp_path, sig):
    out = tmp_path / "grid.csv"
    proc = subprocess.Popen(sweep_cmd(out, "--scheduler", cluster.scheduler_address), cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(part_path(out), proc)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1].startswith("hover-twin: interrupted;") and "--resume" in stderr
    kept = read_rows(part_path(out))
    assert 5 <= len(kept) < 125 and not out.exists()
    proc = subprocess.run(sweep_cmd(out, "--resume", "--workers", "1"), cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = read_rows(out)
    assert [r["run"] for r in rows] == list(range(125))
    by_run = {r["run"]: r for r in rows}
    assert same_rows([by_run[r["run"]] for r in kept], kept)
