#!/usr/bin/env python3
"""What a Rerun recording costs a run: wall time with an .rrd against the same run without.

    python scripts/bench_recording.py [--duration S] [--repeats N]

Interleaves plain and recorded runs of the same configuration (each recorded run into a new
file) and reports medians, for the default 20 s run and a 200 s run (target: at most 15 % more
wall time at 200 s), or for one run of ``--duration``; the last line printed is one JSON object.
``scripts/bench.py`` imports :func:`measure_recording_overhead` for its "recording" section.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hover_twin.params import RunConfig, ScenarioParams  # noqa: E402


LONG_DURATION_S = 200.0  # the run the overhead target is set for (<= 0.15)


def measure_recording_overhead(
    config: RunConfig | None = None,
    *,
    repeats: int = 5,
    folder: Path | str | None = None,
    long_duration_s: float | None = LONG_DURATION_S,
) -> dict:
    """Wall time of a run with an .rrd recording against the same run without; medians of ``repeats``.

    Returns ``overhead_fraction`` (median recorded / median plain - 1), ``file_bytes`` (size of the
    .rrd), the two medians ``plain_s`` and ``recorded_s``, and ``repeats``, for ``config`` (default:
    the default 20 s run). Without a ``config`` the same figures of a ``long_duration_s`` run follow
    with the prefix ``long_`` (and ``long_duration_s``), unless ``long_duration_s`` is None.
    """
    from hover_twin.plant import cached_plant

    out = _overhead(config if config is not None else RunConfig(), repeats, folder)
    if config is None and long_duration_s:
        base = RunConfig()
        long = dataclasses.replace(base, scenario=dataclasses.replace(base.scenario, duration=long_duration_s))
        cached_plant(long.plant, long.rates)
        out["long_duration_s"] = long_duration_s
        out.update({f"long_{key}": value for key, value in _overhead(long, repeats, folder).items() if key != "repeats"})
        if long_duration_s == LONG_DURATION_S:
            out["overhead_fraction_200s"] = out["long_overhead_fraction"]  # the target's name (<= 0.15)
    return out


def _overhead(config: RunConfig, repeats: int, folder) -> dict:
    from hover_twin.recording import record_run
    from hover_twin.plant import cached_plant
    from hover_twin.core.simulation import simulate

    cached_plant(config.plant, config.rates)
    simulate(config)  # warm up: model compile, lookup tables, imports
    plain, recorded = [], []
    size = 0
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        record_run(config, rrd=Path(tmp) / "warmup.rrd")  # warm up rerun
        for i in range(repeats):
            # a new file each time: renaming onto an existing file makes ext4 write it out at once
            # (auto_da_alloc), a cost of overwriting, not of recording
            path = Path(tmp) / f"run{i}.rrd"
            start = time.perf_counter()
            simulate(config)
            plain.append(time.perf_counter() - start)
            start = time.perf_counter()
            record_run(config, rrd=path)
            recorded.append(time.perf_counter() - start)
            size = os.path.getsize(path)
    plain_s, recorded_s = statistics.median(plain), statistics.median(recorded)
    return {
        "overhead_fraction": recorded_s / plain_s - 1.0,
        "file_bytes": size,
        "plain_s": plain_s,
        "recorded_s": recorded_s,
        "repeats": repeats,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="one run of this many seconds (default: 20 s and 200 s)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    config = None if args.duration is None else RunConfig(scenario=ScenarioParams(duration=args.duration))
    out = measure_recording_overhead(config, repeats=args.repeats)
    for prefix in ("", "long_"):
        if f"{prefix}plain_s" in out:
            duration = out.get("long_duration_s") if prefix else (config or RunConfig()).scenario.duration
            plain, recorded, fraction = out[prefix + "plain_s"], out[prefix + "recorded_s"], out[prefix + "overhead_fraction"]
            print(
                f"{duration:g} s run: plain {plain:.3f} s, recorded {recorded:.3f} s, overhead {100 * fraction:.1f} %, "
                f"file {out[prefix + 'file_bytes'] / 1e6:.1f} MB (medians of {args.repeats})"
            )
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
