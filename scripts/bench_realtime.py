#!/usr/bin/env python3
"""Real-time figures of ``hover-twin serve`` against ``hover-twin drive`` over loopback.

    python scripts/bench_realtime.py [--duration 60] [--controller paper|lqr] [--no-rt] [--rt-priority N]

Starts the server (default configuration, the paper's scenario with its 10 % noise; no CSV or
.rrd) on a free port and the paper's controller as a client, both as their own processes, for
``--duration`` seconds of wall time, and reads the server's ``--stats``. By default both run under
SCHED_FIFO at ``--rt-priority`` (10) when the system allows it, else with normal scheduling (the
JSON says which: ``rt_priority``, null for none); ``--no-rt`` asks for normal scheduling.

Targets: ``late_fraction`` <= 0.001 (periods whose command was late or missing),
``lateness_p99_us`` <= 500 (period start after its deadline), ``latency_p99_us`` <= 1000 (state
sent to command received). ``cpu_fraction``: the server process's CPU time per period (the paced
loop with its spin before each deadline, and the output thread) as a fraction of the period. The
machine's load average before and after is in the JSON too (a shared machine: other work shows
in the figures). The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from hover_twin import controllers
from hover_twin.realtime.packets import announced_port

ROOT = Path(__file__).resolve().parent.parent
TARGETS = {"late_fraction": 0.001, "lateness_p99_us": 500.0, "latency_p99_us": 1000.0}


def rt_allowed(priority: int) -> bool:
    try:
        previous = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        os.sched_setscheduler(0, *previous)
        return True
    except (OSError, AttributeError):
        return False


def command(*args: str) -> list[str]:
    return [sys.executable, "-m", "hover_twin", *args]


def measure(duration_s: float, controller: str, rt_priority: int | None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    rt = ["--rt-priority", str(rt_priority)] if rt_priority else []
    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "stats.json"
        load_before = os.getloadavg()
        server = subprocess.Popen(
            command("serve", "--bind", "127.0.0.1:0", "--duration", f"{duration_s:g}", "--stats", str(stats_path), *rt),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )  # fmt: skip
        drive = None
        try:
            port = announced_port(server)
            drive = subprocess.Popen(
                command("drive", "--controller", controller, "--server", f"127.0.0.1:{port}", *rt),
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
            )  # fmt: skip
            d_out, d_err = drive.communicate(timeout=duration_s + 120)
            s_out, s_err = server.communicate(timeout=60)
        finally:
            for p in (server, drive):
                if p is not None and p.poll() is None:
                    p.kill()
                    p.wait(10)
        if server.returncode != 0 or drive.returncode != 0:
            raise RuntimeError(f"serve exited {server.returncode}, drive {drive.returncode}: {s_err.strip()} {d_err.strip()}")
        stats = json.loads(stats_path.read_text())
    stats["load_average_before"] = [round(x, 2) for x in load_before]
    stats["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    stats["rt_priority"] = rt_priority
    stats["controller"] = controller
    stats["cores"] = os.cpu_count()
    stats["targets_met"] = {key: stats[key] is not None and stats[key] <= limit for key, limit in TARGETS.items()}
    return stats


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="wall seconds (default 60)")
    parser.add_argument("--controller", choices=controllers.NAMES, default=controllers.DEFAULT)
    parser.add_argument("--rt-priority", type=int, default=10, help="SCHED_FIFO priority of both sides (default 10)")
    parser.add_argument("--no-rt", action="store_true", help="normal scheduling on both sides")
    args = parser.parse_args(argv)
    priority = None if args.no_rt or not rt_allowed(args.rt_priority) else args.rt_priority
    figures = measure(args.duration, args.controller, priority)
    print(f"scheduling:             {'SCHED_FIFO ' + str(priority) if priority else 'normal'} on both sides, {figures['cores']} cores")
    print(f"load average before / after: {figures['load_average_before']} / {figures['load_average_after']}")
    print(f"periods:                {figures['periods']} ({figures['wall_s']:.1f} s)")
    print(f"late or missing:        {figures['late_or_missing']} ({figures['late_fraction']:.5f}, target <= 0.001)")
    print(f"dropped packets:        {figures['dropped_packets']}")
    print(f"period start lateness:  p50 {figures['lateness_p50_us']:.0f}  p99 {figures['lateness_p99_us']:.0f} (target <= 500)  max {figures['lateness_max_us']:.0f} us")
    print(f"command latency:        p50 {figures['latency_p50_us']:.0f}  p99 {figures['latency_p99_us']:.0f} (target <= 1000)  max {figures['latency_max_us']:.0f} us")
    print(f"server CPU per period:  {100 * figures['cpu_fraction']:.1f} % of the period")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
