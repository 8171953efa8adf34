#!/usr/bin/env python3
"""A controller of your own against the twin in real time, through ``hover_twin.realtime.hil``.

    hover-twin serve --duration 20 --csv served.csv      # one terminal (or another machine: --bind 0.0.0.0:18920)
    python scripts/hil_example.py --server 127.0.0.1:18920

A PD law per axis on the encoder angles (rates by finite differences through a 20 ms low-pass:
one count per period is 0.38 rad/s), written in the rig's own
terms: read three counts, write four voltages, every 2 ms. It holds the frame level (roll, pitch
and yaw to zero); the motor mixing inverts eq. (5) of the twin's rotor layout around a bias
voltage. Anything else that speaks the packets (Simulink's UDP blocks, C, MATLAB) works the same.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hover_twin import hil  # noqa: E402

V_BIAS = 6.0  # V: every motor's voltage at zero command
KP = (380.0, 380.0, 1200.0)  # V^2 per rad (roll, pitch, yaw)
KD = (130.0, 130.0, 850.0)  # V^2 per rad/s
V_MAX = 24.0
RATE_FILTER_S = 0.02  # time constant of the rates' low-pass


def mix(u1: float, u2: float, u3: float) -> tuple[float, float, float, float]:
    """V1..V4 with V4^2 - V2^2 = u1, V3^2 - V1^2 = u2, V1^2 - V2^2 + V3^2 - V4^2 = u3 (eq. 5), around V_BIAS."""
    b = V_BIAS * V_BIAS
    squares = (b - u2 / 2 + u3 / 4, b - u1 / 2 - u3 / 4, b + u2 / 2 + u3 / 4, b + u1 / 2 - u3 / 4)
    return tuple(min(math.sqrt(max(s, 0.0)), V_MAX) for s in squares)


def run(server: str, timeout_s: float = 10.0) -> hil.State:
    """Hold the frame level until the server ends the run; its final state."""
    previous, rates = None, (0.0, 0.0, 0.0)
    with hil.connect(server) as rig:
        for state in rig.states(wait_s=timeout_s):
            angles = state.angles_rad
            if previous is not None and state.time_s > previous[0]:
                dt = state.time_s - previous[0]
                a = dt / (RATE_FILTER_S + dt)
                rates = tuple(r + a * ((x - p) / dt - r) for r, x, p in zip(rates, angles, previous[1]))
            previous = (state.time_s, angles)
            u = [-kp * a - kd * r for kp, kd, a, r in zip(KP, KD, angles, rates)]
            rig.send(state.k, mix(*u))
        return rig.final


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", default="127.0.0.1:18920", metavar="HOST:PORT")
    args = parser.parse_args(argv)
    final = run(args.server)
    print(f"the server ended the run: {final.status_name} at t = {final.time_s:.3f} s")
    return 0 if final.status == hil.COMPLETED else 1


if __name__ == "__main__":
    sys.exit(main())
