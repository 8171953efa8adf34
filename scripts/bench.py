#!/usr/bin/env python3
"""Speed of the twin against the bare MuJoCo step rate of the same model, in one process.

    python scripts/bench.py [--repeats N]

Measures, interleaved and repeated on a shared, noisy machine, where other work only ever slows
a measurement down, so the fastest of the repeats is the least disturbed one:
  bare      a Python loop of mj_step(model, data) on the twin's own compiled default model
  closed    the default 20 s closed-loop run (physics 1 kHz, control 500 Hz), physics steps / s
  ratio     fastest closed / fastest bare (target >= 0.6); ratio_median is the median of the
            per-repeat ratios
Further sections are added by the features they measure (recording overhead, batched sweeps).
The last line printed is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


from hover_twin.params import RunConfig  # noqa: E402
from hover_twin.simulate import cached_plant, simulate  # noqa: E402
from hover_twin.sweep import bare_rate  # noqa: E402  (one definition of the bare loop for both figures)


def closed_loop(config: RunConfig) -> tuple[float, float]:
    result = simulate(config)
    steps = result.n * config.rates.substeps
    return steps / result.wall_time_s, config.scenario.duration / result.wall_time_s


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=11)
    args = parser.parse_args(argv)
    config = RunConfig()
    model = cached_plant(config.plant, config.rates).model
    steps = config.n_periods * config.rates.substeps
    simulate(config)  # warm up caches and the compiled plant
    bare, closed, realtime, ratios = [], [], [], []
    for _ in range(args.repeats):
        b = bare_rate(steps)
        c, rt = closed_loop(config)
        bare.append(b)
        closed.append(c)
        realtime.append(rt)
        ratios.append(c / b)
    figures = {
        "bare_steps_per_s": round(max(bare)),
        "closed_loop_steps_per_s": round(max(closed)),
        "ratio": round(max(closed) / max(bare), 3),
        "ratio_median": round(statistics.median(ratios), 3),
        "realtime_factor": round(max(realtime), 1),
        "repeats": args.repeats,
        "model": {"nq": model.nq, "nv": model.nv, "nu": model.nu, "physics_hz": config.rates.physics_hz, "control_hz": config.rates.control_hz},
    }
    print(f"bare mj_step:      {figures['bare_steps_per_s']:>9,} steps/s")
    print(f"closed loop:       {figures['closed_loop_steps_per_s']:>9,} steps/s ({figures['realtime_factor']}x real time)")
    print(f"ratio:             {figures['ratio']:.3f} (fastest of {args.repeats} each; median of the ratios {figures['ratio_median']:.3f}; target >= 0.6)")
    for name in ("recording", "sweep"):
        section = _optional_section(name)
        if section:
            figures[name] = section
    print(json.dumps(figures))
    return 0


def _optional_section(name: str) -> dict | None:
    """Figures of features that bring their own measurement (rerun recording, batched sweeps)."""
    try:
        if name == "recording":
            from hover_twin.rerun_log import measure_recording_overhead

            out = measure_recording_overhead()
        else:
            from hover_twin.sweep import measure_sweep_ratio  # type: ignore[attr-defined]

            out = measure_sweep_ratio()
    except ImportError:
        return None
    print(f"{name}: " + ", ".join(f"{k} = {v}" for k, v in out.items()))
    return out


if __name__ == "__main__":
    sys.exit(main())
