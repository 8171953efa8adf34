#!/usr/bin/env python3
"""A long run with bounded memory: the default scenario for a long simulated time, streamed.

    python scripts/long_run.py [--duration 3600] [--csv PATH]

Prints wall time, peak resident memory, the largest deviation of |q| from 1 and the tracking
error per simulated minute (last line JSON). The tests run a shorter version.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from hover_twin.metrics import compute  # noqa: E402
from hover_twin.params import RunConfig  # noqa: E402
from hover_twin.core.simulation import simulate  # noqa: E402


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


class Watch:
    """Chunk observer: quaternion norm, error angle per simulated minute, memory over time."""

    def __init__(self, control_hz: float):
        self.norm_dev = 0.0
        self.per_minute: dict[int, float] = {}
        self.rss_mb: list[tuple[float, float]] = []
        self.periods_per_minute = int(60 * control_hz)

    def __call__(self, chunk, k0, k1):
        self.norm_dev = max(self.norm_dev, float(np.max(np.abs(np.linalg.norm(chunk.quat_wxyz, axis=1) - 1.0))))
        minute = k0 // self.periods_per_minute
        self.per_minute[minute] = max(self.per_minute.get(minute, 0.0), float(chunk.error_angle_deg.max()))
        if k0 % (10 * self.periods_per_minute) == 0:
            self.rss_mb.append((k0 / self.periods_per_minute, peak_rss_mb()))


def long_run(duration_s: float) -> dict:
    config = dataclasses.replace(RunConfig(), scenario=dataclasses.replace(RunConfig().scenario, duration=duration_s))
    watch = Watch(config.rates.control_hz)
    start = time.perf_counter()
    result = simulate(config, keep_history=False, on_chunk=watch)
    wall = time.perf_counter() - start
    m = compute(result)
    minutes = sorted(watch.per_minute)
    return {
        "duration_s": duration_s,
        "status": result.status.value,
        "wall_s": round(wall, 1),
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "rss_mb_by_minute": watch.rss_mb,
        "max_quat_norm_deviation": watch.norm_dev,
        "max_error_deg_first_minute": watch.per_minute[minutes[0]],
        "max_error_deg_after_first_minute": max((watch.per_minute[k] for k in minutes[1:]), default=math.nan),
        "max_error_deg_last_minute": watch.per_minute[minutes[-1]],
        "rms_error_deg_t_ge_10s": m.rms_error_deg,
        "saturated_fraction": m.saturated_fraction,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0)
    args = parser.parse_args(argv)
    out = long_run(args.duration)
    for key, value in out.items():
        if key != "rss_mb_by_minute":
            print(f"{key:34s} {value}")
    print(json.dumps(out))
    return 0 if out["status"] == "completed" else 3


if __name__ == "__main__":
    sys.exit(main())
