"""A sweep's units on a Dask cluster: ``hover-twin sweep --scheduler tcp://HOST:PORT``.

The units are the local sweep's (:func:`hover_twin.sweep.runner._units`: batches of runs of one
structure), only smaller, so that every worker gets several; each worker runs a unit with
:func:`hover_twin.sweep.runner.run_unit` on the same compiled batched core in as many threads as
its ``--nthreads``, one unit at a time per worker process. The task graph holds RunSpecs (frozen
dataclasses) going out and row dicts coming back, nothing else; rows come back as units finish
(:func:`distributed.as_completed`) and go through the caller's ``on_rows``, as in the local sweep,
and are the local sweep's rows bit for bit (a row depends on its run alone) when every worker
has this machine's CPU (and build): numba compiles for the host CPU and libm and OpenBLAS pick code
paths per CPU, so a worker on another CPU gives rows that agree to rounding only (a chaotic run,
past a breaking point, grows that into other figures). Such a cluster is not refused; the sweep
says so in one line (:func:`mixed_cpus`).

Faults:

- the scheduler unreachable, no worker, or a worker with another hover_twin (version and source),
  mujoco, numba or numpy: :class:`ClusterRefused` before any run (exit 2, one line); a worker
  that joins later with other versions refuses its first unit, and the sweep stops the same way;
- a worker lost mid-sweep: Dask reruns its units elsewhere; a unit whose workers died
  ``distributed.scheduler.allowed-failures`` times over, or no worker at all for
  :data:`NO_WORKER_S`: :class:`WorkersLost` (exit 3, finished rows kept);
- the scheduler lost mid-sweep (connection closed, or no answer within :data:`PING_TIMEOUT_S`):
  :class:`SchedulerLost` (exit 3, finished rows kept, ``--resume`` continues, locally or not);
- SIGINT or SIGTERM: the KeyboardInterrupt goes up as in the local sweep; the units still
  running are released with the client.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import functools
import hashlib
import logging
import platform
import threading
import time
import uuid
from pathlib import Path
from typing import Callable, NoReturn, Sequence

import llvmlite.binding
import mujoco
import numba
import numpy

import hover_twin  # its __version__ read at each call

from .. import plant
from ..errors import HoverTwinError
from .plan import RunSpec
from .runner import Progress, _units, run_unit

CONNECT_TIMEOUT_S = 4.0  # reaching the scheduler at the start (the whole refusal stays within 10 s)
WORKER_WAIT_S = 10.0  # a scheduler without workers at the start
PING_EVERY_S = 2.0  # liveness of the scheduler while units run
PING_TIMEOUT_S = 4.0  # with PING_EVERY_S: a hung scheduler is found within about 7 s
NO_WORKER_S = 60.0  # units waiting with no worker at all: the cluster is gone
FETCH_TIMEOUT_S = 5.0  # rows of a finished unit coming over (small: a few kB per run)
FETCH_TRIES = 3
UNITS_PER_WORKER = 4  # load balance and work lost with a worker, against per-unit overhead
VERSIONED = ("hover_twin", "mujoco", "numba", "numpy")  # another version of one of these: refused


class ClusterError(HoverTwinError):
    """The cluster could not run the sweep; ``status`` names the case."""

    status = "cluster error"


class ClusterRefused(ClusterError):
    """Bad input: the scheduler unreachable, no worker, or a worker that would not give the same rows."""

    status = "error"
    argument = "scheduler"


class VersionRefused(ClusterRefused):
    """A worker with other versions of the packages that make the rows."""


class WorkersLost(ClusterError):
    """Units that kept losing their workers, or no worker left."""

    status = "workers lost"


class SchedulerLost(WorkersLost):
    """The connection to the scheduler is gone."""

    status = "scheduler lost"


# ------------------------------------------------------------------------------------- versions

_ROW_FREE = ("cli", "recording", "env", "identify", "__pycache__")  # parts of the package that never touch a row


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """A digest of the hover_twin source that makes the rows (and the MJCF model): two checkouts
    with the same version number but other code do not mix."""
    root = Path(__file__).resolve().parent.parent
    files = sorted(
        p for p in root.rglob("*.py") if not set(p.relative_to(root).parts[:-1]) & set(_ROW_FREE) and p.name != "output.py"
    )
    files.append(Path(plant.DEFAULT_MODEL))
    h = hashlib.sha256()
    for p in files:
        h.update(str(p.relative_to(root) if p.is_relative_to(root) else p.name).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


@functools.lru_cache(maxsize=1)
def cpu_model() -> str:
    """This machine's CPU as it matters to the rows: its model name and the target numba compiles for."""
    name = ""
    try:
        with open("/proc/cpuinfo") as f:
            name = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    name = name or platform.processor() or platform.machine() or "unknown CPU"
    return f"{name} ({llvmlite.binding.get_host_cpu_name()})"


def versions() -> dict[str, str]:
    """The versions of the packages that make the rows, and the CPU, in this process (read at each call)."""
    return {
        "hover_twin": f"{hover_twin.__version__} (source {source_digest()})",
        "mujoco": mujoco.__version__,
        "numba": numba.__version__,
        "numpy": numpy.__version__,
        "cpu": cpu_model(),
    }


def mismatch(worker: str, theirs: dict, mine: dict) -> str:
    """One line naming each package whose versions differ (and the CPUs, if they differ too), or ''."""
    diff = [k for k in VERSIONED if theirs.get(k) != mine.get(k)]
    if not diff:
        return ""
    if theirs.get("cpu", mine.get("cpu")) != mine.get("cpu"):
        diff.append("cpu")
    there = ", ".join(f"{k} {theirs.get(k, 'missing')}" for k in diff)
    here = ", ".join(f"{k} {mine.get(k)}" for k in diff)
    return f"scheduler: worker {worker} runs {there}, this machine {here}: refused (rows would differ; install the same versions)"


def mixed_cpus(reports: dict[str, dict], mine: dict) -> str:
    """One line if some worker has another CPU than this machine (its rows agree to rounding only), or ''."""
    other = sorted({r.get("cpu", "unknown CPU") for r in reports.values() if isinstance(r, dict) and r.get("cpu") != mine.get("cpu")})
    if not other:
        return ""
    return (f"workers on another CPU ({', '.join(other)}; this machine {mine.get('cpu')}): their rows agree with a local sweep "
            "to rounding only, not bit for bit (runs past a breaking point may differ more)")  # fmt: skip


# ---------------------------------------------------------------------------------------- worker

_UNIT_LOCK = threading.Lock()  # one unit at a time per worker process, in all of its threads


def run_unit_remote(specs: Sequence[RunSpec], vary: tuple, expected: dict) -> list[dict]:
    """A Dask task: the rows of one unit, on the worker's own compiled core in ``--nthreads`` threads."""
    try:
        from distributed import get_worker

        worker = get_worker()
        address, nthread = worker.address, int(getattr(getattr(worker, "state", worker), "nthreads", 1))
    except (ImportError, ValueError):  # not on a worker (called directly)
        address, nthread = "(local)", 1
    refused = mismatch(address, versions(), expected)
    if refused:
        raise VersionRefused(refused)
    with _UNIT_LOCK:
        return run_unit(specs, nthread, None, vary)


# ---------------------------------------------------------------------------------------- client


def quiet_logs() -> None:
    """Silence distributed's own log lines in this process (reconnecting, closing, a worker's
    error): a command's one-line messages say what happened."""
    try:
        import distributed  # noqa: F401  (sets its loggers' levels on import)
    except ImportError:
        return
    names = [n for n in logging.root.manager.loggerDict if n == "distributed" or n.startswith("distributed.")]
    for name in ["distributed", *names]:
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


class DaskSweep:
    """A client of a running Dask cluster, checked to give the local rows. Use :func:`connect`."""

    def __init__(self, client, address: str, mine: dict):
        self.client, self.address, self.versions = client, address, mine
        self.note = ""  # a mixed-CPU cluster: rows to rounding only (see mixed_cpus)

    def close(self) -> None:
        """Release every unit of this client and disconnect (bounded: the scheduler may be gone)."""
        client, self.client = self.client, None
        if client is not None:
            try:
                client.close(timeout=3)
            except Exception:  # a scheduler already gone: nothing left to release
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def nthreads(self, timeout: float = PING_TIMEOUT_S) -> dict[str, int]:
        """Threads of every worker now, asked of the scheduler; SchedulerLost without an answer in ``timeout`` s."""

        async def ask():
            return await asyncio.wait_for(self.client.scheduler.ncores(), timeout)

        if self.client is None or self.client.status not in ("running", "newly-created"):
            raise SchedulerLost(f"{self.address}: the connection closed")
        try:
            return dict(self.client.sync(ask))
        except (asyncio.TimeoutError, TimeoutError):
            raise SchedulerLost(f"{self.address}: no answer within {timeout:g} s") from None
        except Exception as exc:  # CommClosedError and friends
            raise SchedulerLost(f"{self.address}: {_one_line(exc)}") from None

    def check_workers(self) -> dict[str, dict]:
        """Versions of every worker; VersionRefused naming both versions if one differs from ours."""
        reports = self.client.run(versions, on_error="return")
        for worker, theirs in sorted(reports.items()):
            if isinstance(theirs, BaseException):
                raise VersionRefused(
                    f"scheduler: worker {worker} cannot report its versions (is hover_twin installed there?): {_one_line(theirs)}"
                )
            refused = mismatch(worker, theirs, self.versions)
            if refused:
                raise VersionRefused(refused)
        self.note = mixed_cpus(reports, self.versions)
        return reports

    def _cancelled(self, span: str, exc: BaseException) -> NoReturn:
        """Raise SchedulerLost or WorkersLost for a unit the cluster cancelled."""
        why = getattr(exc, "msg", "") or getattr(exc, "reason", "") or _one_line(exc)
        if self.client.status != "running" or "connection" in str(exc).lower():
            raise SchedulerLost(f"{self.address}: the connection closed")
        raise WorkersLost(f"{self.address}: the unit of {span} was cancelled by the cluster ({why})")

    def execute(
        self,
        specs: Sequence[RunSpec],
        *,
        max_batch: int = 128,
        on_rows: Callable[[list[dict]], None] | None = None,
        progress: Progress | None = None,
        vary: tuple = (),
        units_per_worker: int = UNITS_PER_WORKER,
    ) -> list[dict]:
        """Run ``specs`` on the cluster; ``on_rows`` sees the rows of every finished unit, once each.
        Raises WorkersLost, SchedulerLost or VersionRefused (the rows reported so far stand)."""
        from distributed import as_completed

        client = self.client
        units = _units(specs, max(1, units_per_worker * len(self.nthreads())), max_batch)
        pending, futures = self._submit(units, vary)
        done = as_completed(futures, loop=client.loop)
        rows: list[dict] = []
        seen: set[int] = set()
        fetches: dict[str, int] = {}
        watch = _Liveness(self)
        try:
            while pending:
                batch = done.next_batch(block=False)
                if not batch:
                    watch.check(len(pending))
                    time.sleep(0.02)
                    continue
                for future in batch:
                    unit = pending.pop(future.key, None)
                    if unit is None:  # never twice
                        continue
                    unit_rows = self._fetch(future, unit, fetches)
                    if unit_rows is None:  # the cluster recomputes rows it lost: wait for them again
                        pending[future.key] = unit
                        done.add(future)
                        continue
                    _check_runs(self.address, unit, unit_rows, seen)
                    rows.extend(unit_rows)
                    if progress is not None:
                        progress.add(periods=sum(s.config.n_periods for s in unit), runs=len(unit_rows))
                    if on_rows is not None:
                        on_rows(unit_rows)
        finally:
            if pending and client.status == "running":
                try:  # a message to the scheduler, no answer awaited; the client's close releases them anyway
                    client.cancel([f for f in futures if f.key in pending])
                except Exception:
                    pass
        return rows

    def _submit(self, units: list[list[RunSpec]], vary: tuple) -> tuple[dict[str, list[RunSpec]], list]:
        """One task per unit, under a key of its own (plan, first run, this call); (units by key, futures)."""
        token = uuid.uuid4().hex[:8]
        pending: dict[str, list[RunSpec]] = {}
        futures = []
        for unit in units:
            key = f"hover-twin-unit-{unit[0].plan_hash or 'x'}-{unit[0].index}-{token}"
            futures.append(self.client.submit(run_unit_remote, list(unit), tuple(vary), self.versions, key=key, pure=False))
            pending[key] = list(unit)
        return pending, futures

    def _fetch(self, future, unit: list[RunSpec], fetches: dict[str, int]) -> list[dict] | None:
        """The rows of a finished unit; None if they were lost on the way (the cluster computes them again;
        ``fetches`` counts the tries). Raises the cluster's faults as WorkersLost, SchedulerLost,
        VersionRefused, and a worker's own exception with its traceback."""
        from distributed.client import FutureCancelledError

        try:
            from distributed.scheduler import KilledWorker
        except ImportError:  # pragma: no cover
            from distributed import KilledWorker

        span = f"runs {unit[0].index}..{unit[-1].index}"
        if future.status == "cancelled":
            try:
                future.result()
            except Exception as exc:  # FutureCancelledError
                self._cancelled(span, exc)
        if future.status == "error":
            exc = future.exception()
            if isinstance(exc, ClusterRefused):
                raise type(exc)(str(exc))
            if isinstance(exc, KilledWorker):
                raise WorkersLost(
                    f"{self.address}: the unit of {span} lost its worker too often (distributed.scheduler.allowed-failures): {exc}"
                )
            future.result()  # the worker's exception, with its traceback
        try:
            return future.result(timeout=FETCH_TIMEOUT_S)
        except FutureCancelledError as exc:  # cancelled after its status was read (the scheduler went meanwhile)
            self._cancelled(span, exc)
        except (OSError, TimeoutError) as exc:  # CommClosedError: the scheduler, or the worker holding the rows, gone
            self.nthreads()  # SchedulerLost if it is the scheduler
            fetches[future.key] = fetches.get(future.key, 0) + 1
            if fetches[future.key] > FETCH_TRIES:
                raise WorkersLost(f"{self.address}: the rows of {span} could not be fetched: {_one_line(exc)}") from None
            return None


class _Liveness:
    """While units wait: the scheduler asked every :data:`PING_EVERY_S` (SchedulerLost without an answer),
    WorkersLost after :data:`NO_WORKER_S` without any worker."""

    def __init__(self, cluster: DaskSweep):
        self.cluster = cluster
        self.next_ping = time.monotonic() + PING_EVERY_S
        self.no_worker_since: float | None = None

    def check(self, units_left: int) -> None:
        now = time.monotonic()
        if now < self.next_ping:
            return
        workers = self.cluster.nthreads()
        self.no_worker_since = None if workers else (self.no_worker_since or now)
        if self.no_worker_since is not None and now - self.no_worker_since > NO_WORKER_S:
            raise WorkersLost(f"{self.cluster.address}: no worker for {NO_WORKER_S:g} s, {units_left} units left")
        self.next_ping = time.monotonic() + PING_EVERY_S


def _check_runs(address: str, unit: list[RunSpec], unit_rows: list[dict], seen: set[int]) -> None:
    """The rows of ``unit`` are its runs', in order, and none came before (``seen``, updated)."""
    runs = [r["run"] for r in unit_rows]
    if runs != [s.index for s in unit] or seen & set(runs):
        span = f"runs {unit[0].index}..{unit[-1].index}"
        raise WorkersLost(f"{address}: the unit of {span} came back with rows of other runs")  # pragma: no cover
    seen.update(runs)


def check_address(address: str) -> str:
    """``address`` if it names a scheduler (``tcp://HOST:PORT``, or another scheme of distributed's);
    ClusterRefused otherwise (before a client exists: a client of a malformed address hangs on close)."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    try:
        scheme, location = parse_address(address.strip())
        get_backend(scheme)
        if scheme in ("tcp", "tls", "ws", "wss"):
            host, port = parse_host_port(location, 8786)
            if not host or not 0 < int(port) < 65536:
                raise ValueError("needs a host and a port in 1..65535")
    except (ValueError, TypeError) as exc:
        raise ClusterRefused(f"scheduler: expected tcp://HOST:PORT, got {address!r} ({str(exc).splitlines()[0]})") from None
    return address.strip()


def probe(address: str, timeout: float) -> dict:
    """The scheduler's identity, asked on a connection of our own, the whole exchange bounded by
    ``timeout`` (a Client's own start waits for a handshake without bound: a port that accepts and
    never answers would hang it)."""
    from distributed.comm import connect as open_comm

    async def ask():
        comm = await open_comm(address, timeout=0.8 * timeout)  # its own message (refused, no route) first
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="hover-twin-probe")
    try:  # a thread of its own: asyncio.run needs a thread without a running loop
        answer = pool.submit(asyncio.run, asyncio.wait_for(ask(), timeout)).result(timeout + 1)
    except (concurrent.futures.TimeoutError, asyncio.TimeoutError, TimeoutError):
        raise TimeoutError(f"no answer within {timeout:g} s") from None
    finally:
        pool.shutdown(wait=False)
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise OSError(f"not a Dask scheduler (it answered {str(answer)[:60]!r})")
    return answer


def connect(address: str, *, timeout: float = CONNECT_TIMEOUT_S, worker_wait: float = WORKER_WAIT_S) -> DaskSweep:
    """A client of the scheduler at ``address`` with at least one worker, every worker checked to run
    our versions; ClusterRefused (one line, starting ``scheduler:``) otherwise."""
    try:
        import distributed
    except ImportError:
        raise ClusterRefused("scheduler: needs Dask distributed: pip install 'hover-twin[distributed]'") from None

    address = check_address(address)
    mine = versions()
    try:
        probe(address, timeout)
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except Exception as exc:
        raise ClusterRefused(f"scheduler: cannot reach {address}: {_one_line(exc)}") from None
    cluster = DaskSweep(client, address, mine)
    try:
        try:
            client.wait_for_workers(1, timeout=worker_wait)
        except (TimeoutError, asyncio.TimeoutError):
            raise ClusterRefused(
                f"scheduler: no worker at {address} after {worker_wait:g} s (start some: dask worker {address})"
            ) from None
        cluster.check_workers()
    except BaseException:
        cluster.close()
        raise
    return cluster
