#!/usr/bin/env python3
"""The paper grid on a local Dask cluster against the local sweep, on this machine.

    python scripts/bench_dask.py [--repeats N] [--quick]

dask_over_local = wall time of the paper grid (125 initial conditions x pitch, roll, 20 s) through a
``distributed.LocalCluster`` of two single-thread worker processes / wall time of the local sweep
(``execute(specs, workers=2)``), target <= 1.3. The cluster is started once (as a user's cluster
would be running already) and each repeat runs the whole grid through it; the first unit on each
worker process loads the compiled core from the numba cache, within the measured time. Repeats
alternate local and Dask; the fastest of each counts (other work on a shared machine only slows a
measurement down). The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    """Equal run for run, value for value (NaN equal to NaN)."""

    def same(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))

    a, b = sorted(a, key=lambda r: r["run"]), sorted(b, key=lambda r: r["run"])
    return len(a) == len(b) and all(ra.keys() == rb.keys() and all(same(ra[k], rb[k]) for k in ra) for ra, rb in zip(a, b))


def measure_dask_over_local(repeats: int = 3, workers: int = 2) -> dict:
    from distributed import LocalCluster

    from hover_twin.params import RunConfig
    from hover_twin.sweep import PAPER_ANGLES, PAPER_SCENARIOS, SweepRequest, SweepSettings, execute, plan
    from hover_twin.sweep.dask_runner import connect

    specs = plan(SweepRequest(RunConfig(), SweepSettings(), ics="grid", angles=PAPER_ANGLES, scenarios=PAPER_SCENARIOS))
    execute(specs[:4], workers=workers)  # compile or load the batched loop here
    local_walls, dask_walls = [], []
    same = True
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0") as cluster:
        fresh = True
        for _ in range(repeats):
            t0 = time.perf_counter()
            local = execute(specs, workers=workers)
            local_walls.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            with connect(cluster.scheduler_address) as sweep:
                remote = sweep.execute(specs)
            dask_walls.append(time.perf_counter() - t0)
            if fresh:  # the first repeat includes the workers' imports and numba cache loads
                first_dask = dask_walls[-1]
                fresh = False
            same = same and _same_rows(local, remote)
    return {
        "grid_runs": len(specs),
        "workers": workers,
        "local_wall_s": round(min(local_walls), 3),
        "dask_wall_s": round(min(dask_walls), 3),
        "dask_first_wall_s": round(first_dask, 3),
        "dask_over_local": round(min(dask_walls) / min(local_walls), 3),
        "rows_equal": same,
        "repeats": repeats,
        "cores": os.cpu_count(),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="one repeat")
    args = parser.parse_args(argv)
    figures = measure_dask_over_local(1 if args.quick else args.repeats)
    print("dask: " + ", ".join(f"{k} = {v}" for k, v in figures.items()))
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
