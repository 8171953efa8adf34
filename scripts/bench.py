#!/usr/bin/env python3
"""Speed of the twin against the bare MuJoCo step rate of the same model, in one process.

    python scripts/bench.py [--repeats N] [--quick]

Measures, interleaved and repeated on a shared, noisy machine, where other work only ever slows
a measurement down, so the fastest of the repeats is the least disturbed one:
  bare        a Python loop of mj_step(model, data) on the twin's own compiled default model, with
              MuJoCo's stage timers as the bindings install them (mjcb_time); the twin's runs switch
              them off (mujoco_c.quiet_engine), so every ratio is also given against a bare loop
              with the timers off (*_timers_off): that one is the twin's own overhead
  closed      the default 20 s closed-loop run (physics 1 kHz, control 500 Hz), physics steps / s,
              with the paper's controller and with Quanser's LQR
  ratio       fastest closed / fastest bare (target >= 0.85); ratio_lqr the same for the LQR
  policy      the same run with the learned policy (--policy, default the shipped one):
              policy_over_paper, its fastest over the paper law's (target >= 0.9)
  sweep       the paper grid (125 initial conditions x pitch, roll, 20 s) on every core, against
              the bare rate of as many bare loops running at once (ratio_parallel_bare, target <= 1.15)
  recording   a 20 s and a 200 s run with --rrd against the same run without (target <= 0.15 at 200 s)
  cold/warm   a whole `hover-twin run` process with an empty compile cache (cold, target <= 15 s)
              and with a filled one (warm, target <= 1.5 s)
  warm_start_over_imports
              a warm `hover-twin run --duration 1` process over a bare `python -c "import numpy,
              scipy.linalg, mujoco"` one, the two alternated, median of the pairs' ratios (target
              <= 2.0): what the twin's own start-up costs beyond the libraries it cannot do without
The last line printed is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from hover_twin.controllers.policy_params import PolicyParams  # noqa: E402
from hover_twin.params import ControllerParams, RunConfig  # noqa: E402
from hover_twin.plant import cached_plant  # noqa: E402
from hover_twin.core.simulation import simulate  # noqa: E402
from bare_rate import bare_rate, parallel_bare_rate  # noqa: E402


POLICY = ROOT / "scripts" / "policy" / "paper-scenarios.npz"  # the shipped learned policy


def closed_rate(config: RunConfig) -> float:
    result = simulate(config)
    return result.n * config.rates.substeps / result.wall_time_s


def measure_single(repeats: int, policy: Path | None = POLICY) -> dict:
    paper, lqr = RunConfig(), RunConfig(controller=ControllerParams("lqr"))
    learned = RunConfig(controller=ControllerParams("policy"), policy=PolicyParams(str(policy))) if policy and policy.exists() else None
    steps = paper.n_periods * paper.rates.substeps
    simulate(paper), simulate(lqr)  # compile (or load the cache) and build the plant
    if learned is not None:
        simulate(learned)
    bare, bare_off, closed, closed_lqr, closed_policy = [], [], [], [], []
    for _ in range(repeats):
        bare.append(bare_rate(steps))
        bare_off.append(bare_rate(steps, timers=False))
        closed.append(closed_rate(paper))
        closed_lqr.append(closed_rate(lqr))
        if learned is not None:
            closed_policy.append(closed_rate(learned))
    model = cached_plant(paper.plant, paper.rates).model
    return {
        "bare_steps_per_s": round(max(bare)),
        "bare_timers_off_steps_per_s": round(max(bare_off)),
        "closed_loop_steps_per_s": round(max(closed)),
        "closed_loop_lqr_steps_per_s": round(max(closed_lqr)),
        "ratio": round(max(closed) / max(bare), 3),
        "ratio_lqr": round(max(closed_lqr) / max(bare), 3),
        # against a bare loop with MuJoCo's stage timers off too: the twin's own overhead
        "ratio_timers_off": round(max(closed) / max(bare_off), 3),
        "ratio_lqr_timers_off": round(max(closed_lqr) / max(bare_off), 3),
        "ratio_median": round(statistics.median(c / b for c, b in zip(closed, bare)), 3),
        "realtime_factor": round(max(closed) / paper.rates.physics_hz, 1),
        **({"closed_loop_policy_steps_per_s": round(max(closed_policy)), "policy_over_paper": round(max(closed_policy) / max(closed), 3)}
           if closed_policy else {}),
        "repeats": repeats,
        "model": {"nq": model.nq, "nv": model.nv, "nu": model.nu, "physics_hz": paper.rates.physics_hz, "control_hz": paper.rates.control_hz},
    }


def measure_sweep(repeats: int) -> dict:
    """The paper grid (125 x pitch, roll x 20 s) through the sweep's runner on every core."""
    from hover_twin.sweep import PAPER_ANGLES, PAPER_SCENARIOS, SweepRequest, SweepSettings, execute, plan

    cores = os.cpu_count() or 1
    specs = plan(SweepRequest(RunConfig(), SweepSettings(), ics="grid", angles=PAPER_ANGLES, scenarios=PAPER_SCENARIOS))
    steps = sum(s.config.n_periods * s.config.rates.substeps for s in specs)
    execute(specs[:4], workers=cores)  # compile or load the batched loop
    walls, parallel, parallel_off, bares = [], [], [], []
    rows: list[dict] = []
    for _ in range(repeats):
        parallel.append(parallel_bare_rate(cores))
        parallel_off.append(parallel_bare_rate(cores, timers=False))
        bares.append(bare_rate(200_000))
        t0 = time.perf_counter()
        rows = execute(specs, workers=cores)
        walls.append(time.perf_counter() - t0)
    wall, par, par_off, bare = min(walls), max(parallel), max(parallel_off), max(bares)
    return {
        "grid_runs": len(specs),
        "completed": sum(not r["diverged"] for r in rows),
        "cores": cores,
        "physics_steps": steps,
        "parallel_bare_steps_per_s": round(par),
        "wall_s": round(wall, 3),
        "ratio_parallel_bare": round(wall / (steps / par), 3),
        "ratio_parallel_bare_timers_off": round(wall / (steps / par_off), 3),  # the twin's own overhead
        "ratio": round(wall / (steps / (cores * bare)), 3),
        "repeats": repeats,
    }


def measure_start() -> dict:
    """Whole `hover-twin run` processes: with an empty numba cache (as after a fresh install), then with it filled."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(ROOT)}
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "hover_twin", "run"], env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    return {"cold_start_s": round(times[0], 2), "warm_start_s": round(min(times[1:]), 2)}


def hover_twin_command() -> list[str]:
    """The installed console script (what a user runs), else ``python -m hover_twin``."""
    script = Path(sys.executable).with_name("hover-twin")
    return [str(script)] if script.exists() else [sys.executable, "-m", "hover_twin"]


def measure_warm_start_over_imports(pairs: int = 11) -> dict:
    """Median over alternating pairs of (a warm `hover-twin run --duration 1`) / (a bare import of
    numpy, scipy.linalg and mujoco), each a whole process; alternation spreads a slow spell of
    the shared machine over both sides of a pair."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = [*hover_twin_command(), "run", "--duration", "1"]
    bare = [sys.executable, "-c", "import numpy, scipy.linalg, mujoco"]

    def wall(command: list[str]) -> float:
        t0 = time.perf_counter()
        subprocess.run(command, env=env, check=True, capture_output=True, cwd=tempfile.gettempdir())
        return time.perf_counter() - t0

    wall(run)  # fills the compile cache if it is empty: every measured run is warm
    wall(bare)
    runs, imports, ratios = [], [], []
    for _ in range(pairs):
        r, b = wall(run), wall(bare)
        runs.append(r)
        imports.append(b)
        ratios.append(r / b)
    return {
        "warm_start_over_imports": round(statistics.median(ratios), 2),
        "warm_run_1s_s": round(statistics.median(runs), 3),
        "bare_imports_s": round(statistics.median(imports), 3),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=11)
    parser.add_argument("--quick", action="store_true", help="3 repeats of the single run, 1 of the rest")
    parser.add_argument("--start", action="store_true", help="only the start-up figures (warm_start_over_imports)")
    parser.add_argument("--single", action="store_true", help="only the single-run figures (bare, paper, LQR, policy)")
    parser.add_argument("--policy", type=Path, default=POLICY, help="the learned policy of the policy figures (.npz)")
    args = parser.parse_args(argv)
    if args.start:
        figures = measure_warm_start_over_imports(5 if args.quick else args.repeats)
        print(f"start: warm run {figures['warm_run_1s_s']} s, bare imports {figures['bare_imports_s']} s, "
              f"warm_start_over_imports {figures['warm_start_over_imports']} (median of pairs; target <= 2.0)")  # fmt: skip
        print(json.dumps(figures))
        return 0
    repeats = 3 if args.quick else args.repeats
    figures = measure_single(repeats, args.policy)
    print(f"bare mj_step:      {figures['bare_steps_per_s']:>9,} steps/s")
    print(f"closed loop paper: {figures['closed_loop_steps_per_s']:>9,} steps/s ({figures['realtime_factor']}x real time)")
    print(f"closed loop LQR:   {figures['closed_loop_lqr_steps_per_s']:>9,} steps/s")
    if "policy_over_paper" in figures:
        print(f"closed loop policy:{figures['closed_loop_policy_steps_per_s']:>9,} steps/s, "
              f"policy_over_paper {figures['policy_over_paper']:.3f} (target >= 0.9)")  # fmt: skip
    print(f"ratio:             {figures['ratio']:.3f}, LQR {figures['ratio_lqr']:.3f} (fastest of {repeats}; target >= 0.85)")
    print(
        f"bare, timers off:  {figures['bare_timers_off_steps_per_s']:>9,} steps/s; ratio against it "
        f"{figures['ratio_timers_off']:.3f}, LQR {figures['ratio_lqr_timers_off']:.3f}"
    )
    if args.single:
        print(json.dumps(figures))
        return 0
    figures.update(measure_start())
    print(f"start: cold {figures['cold_start_s']} s (target <= 15), warm {figures['warm_start_s']} s (target <= 1.5)")
    figures.update(measure_warm_start_over_imports(5 if args.quick else 11))
    print(f"start: warm_start_over_imports {figures['warm_start_over_imports']} (median of pairs; target <= 2.0)")
    figures["sweep"] = measure_sweep(1 if args.quick else 3)
    figures["sweep"]["dask_over_local"] = __import__("bench_dask").measure_dask_over_local(1 if args.quick else 3)["dask_over_local"]  # target <= 1.3
    print("sweep: " + ", ".join(f"{k} = {v}" for k, v in figures["sweep"].items()))
    from bench_recording import measure_recording_overhead

    figures["recording"] = measure_recording_overhead()
    print("recording: " + ", ".join(f"{k} = {v}" for k, v in figures["recording"].items()))
    figures["env"] = __import__("bench_env").measure_env(3 if args.quick else 5)  # single_steps_per_s, vector_ratio, ...
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
