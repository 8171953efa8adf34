#!/usr/bin/env python3
"""Where each controller breaks: the paper's law, Quanser's LQR and the learned policy side by side, same seeds.

    python scripts/robustness_study.py [--out scripts/report] [--duration S] [--seeds N] [--policy FILE.npz]

Regenerates ``robustness.md`` and ``robustness_*.png`` in ``--out`` (default scripts/report/).
Every run starts at rest and tracks the paper's experiment references (``pitch-experiment``,
``roll-experiment``: 10 sin(0.5 t) deg on one tilt axis, a 10 deg step on the other), with the
paper's 10 % quaternion noise and the 8192-count encoders, seeds 0..N-1; one axis changes at a time:

  (a) B scale factor 0.5..60 (true b and d scaled, as check-gains; the paper's family from
      5..25 deg starts, its criterion: every run below 5 deg over the last quarter)
  (b) measurement noise 0..20 %
  (c) a constant body torque on x, y or z, grown until a run diverges or leaves 5 deg
  (d) Ornstein-Uhlenbeck gusts (time constant 0.5 s) of growing standard deviation on all axes
  (e) one motor at 50 % thrust and drag torque from t = 5 s, each motor in turn
  (f) measurement delay 0..10 control periods (and on to 50, to find where it breaks)
  (g) first-order motor lag 0..50 ms (and on to 200 ms)

For each value: RMS error angle for t >= 10 s, max error angle for t >= 4 s, the fraction of periods
with a motor at V_max, and the breaking point: the first value at which a run faults, diverges
or its max error angle after 4 s exceeds 5 deg. Every number in the report is measured here.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hover_twin.files import save_figure, write_text  # noqa: E402
from hover_twin.sweep.scale import scale_sweep  # noqa: E402
from hover_twin.controllers.lqr_params import LqrParams  # noqa: E402
from hover_twin.params import ControllerParams, RunConfig  # noqa: E402
from hover_twin.sweep import SweepRequest, SweepSettings, execute, plan  # noqa: E402
from hover_twin.sweep.vary import Axis  # noqa: E402

CONTROLLERS = ("paper", "lqr", "policy")
LABELS = {"paper": "paper (quaternion output feedback)", "lqr": f"Quanser LQR (V_bias {LqrParams().bias_voltage:g} V)",
          "policy": "learned policy (PPO, MLP)"}  # fmt: skip
POLICY = ROOT / "scripts" / "policy" / "paper-scenarios.npz"  # the shipped policy (scripts/train_policy.py)
SCENARIOS = ("pitch-experiment", "roll-experiment")
LIMIT_DEG = 5.0  # a run "leaves" the test when its max error angle after 4 s exceeds this
TORQUE_GRID = (0.0, 0.025, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6)  # N m
BISECTIONS = 5
# a broken run (past a breaking point) is chaotic: rounding differences between CPUs (numba compiles
# for the host CPU; libm and OpenBLAS pick code paths per CPU) grow into other digits there
MACHINE_DEPENDENT = "†"
BROKEN = f" (broken{MACHINE_DEPENDENT})"
MACHINE_NOTE = (f"{MACHINE_DEPENDENT} A broken run is past its breaking point, where the run is chaotic: its figures are machine-dependent. "
                "The twin is bit-identical on one machine and build, but numba compiles for the host CPU and libm and OpenBLAS "
                "pick code paths per CPU, so on another CPU the same code agrees to rounding, which such a run grows into "
                "other digits (the breaking points and the figures of unbroken runs are what another machine reproduces).")  # fmt: skip


def base_config(duration: float, policy: Path = POLICY) -> RunConfig:
    from hover_twin.config import build_config

    return build_config({"scenario": {"name": "pitch-experiment", "duration": duration}, "policy": {"weights": str(policy)}})


def broken(row: dict) -> bool:
    return row["status"] != "completed" or not row["max_error_deg"] <= LIMIT_DEG


def run_axis(base: RunConfig, key: str, values, seeds: int) -> dict:
    """Rows per (controller, value) over the scenarios and seeds: aggregated figures."""
    vary = [Axis(key, tuple(values)), Axis("sensor.seed", tuple(range(seeds)))]
    specs = plan(SweepRequest(base, SweepSettings(), ics="diagonal", angles=(0.0,), scenarios=SCENARIOS, controllers=CONTROLLERS, vary=vary))
    rows = execute(specs)
    out: dict[tuple[str, object], dict] = {}
    for spec, row in zip(sorted(specs, key=lambda s: s.index), sorted(rows, key=lambda r: r["run"])):
        value = dict(spec.varied)[key]
        cell = out.setdefault((row["controller"], value), {"rows": []})
        cell["rows"].append(row)
    for cell in out.values():
        rs = cell["rows"]
        cell["rms"] = max(r["rms_error_deg"] for r in rs)
        cell["max"] = max(r["max_error_deg"] for r in rs)
        cell["sat"] = sum(r["saturated_fraction"] for r in rs) / len(rs)
        cell["broken"] = any(broken(r) for r in rs)
        cell["status"] = ", ".join(sorted({r["status"] for r in rs}))
    return out


def breaking_point(table: dict, controller: str, values) -> object | None:
    for v in values:
        if table[(controller, v)]["broken"]:
            return v
    return None


def torque_break(base: RunConfig, controller: str, axis: int, seeds: int) -> tuple[float, float]:
    """(largest torque held, smallest torque that broke) on one body axis, by grid then bisection;
    (nan, 0) when the controller is broken without any torque."""

    def fails(torque: float) -> bool:
        t = [0.0, 0.0, 0.0]
        t[axis] = torque
        config = dataclasses.replace(base, controller=ControllerParams(controller))
        vary = [Axis("disturbance.torque_body", (tuple(t),)), Axis("sensor.seed", tuple(range(seeds)))]
        rows = execute(plan(SweepRequest(config, SweepSettings(), ics="diagonal", angles=(0.0,), scenarios=SCENARIOS, vary=vary)))
        return any(broken(r) for r in rows)

    if fails(0.0):
        return math.nan, 0.0
    held, broke = 0.0, math.inf
    for torque in TORQUE_GRID[1:]:
        if fails(torque):
            broke = torque
            break
        held = torque
    if math.isfinite(broke):
        for _ in range(BISECTIONS):
            mid = 0.5 * (held + broke)
            if fails(mid):
                broke = mid
            else:
                held = mid
    return held, broke


def _diag(values) -> str:
    return "diag(" + ", ".join(f"{v:g}" for v in values) + ")"


def _held(torque: float) -> str:
    return "broken without any change" if math.isnan(torque) else f"{torque:.3g} N m"


def fmt(v, digits=3) -> str:
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


def axis_table(title: str, unit: str, values, table: dict) -> list[str]:
    lines = [f"| {title} | " + " | ".join(f"{c}: RMS / max / sat" for c in CONTROLLERS) + " |", "|---|" + "---|" * len(CONTROLLERS)]
    for v in values:
        cells = []
        for c in CONTROLLERS:
            cell = table[(c, v)]
            mark = BROKEN if cell["broken"] else ""
            cells.append(f"{cell['rms']:.2f} / {cell['max']:.2f} deg / {100 * cell['sat']:.1f} %{mark}")
        lines.append(f"| {fmt(v) if not isinstance(v, tuple) else v} {unit} | " + " | ".join(cells) + " |")
    return lines


def plot_axis(path: Path, title: str, xlabel: str, xs, table: dict, log: bool = False) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for c in CONTROLLERS:
        for ax, key, ylabel in zip(axes, ("rms", "max", "sat"), ("RMS error, t >= 10 s [deg]", "max error, t >= 4 s [deg]", "periods at V_max")):
            ys = [table[(c, v)][key] for v in xs]
            ax.plot(xs, ys, marker="o", label=LABELS[c])
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            if log:
                ax.set_xscale("log")
    axes[1].axhline(LIMIT_DEG, color="grey", lw=0.8, ls="--")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_scale(path: Path, scale: dict) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for c in CONTROLLERS:
        s = scale[c]
        ax.plot(s.factors, s.worst_error_deg, marker="o", label=LABELS[c])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.axhline(5.0, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("B scale factor")
    ax.set_ylabel("worst last-quarter error [deg]")
    ax.set_title("(a) Input-gain uncertainty")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def plot_bars(path: Path, title: str, labels, values: dict) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    width = 0.8 / len(CONTROLLERS)
    for j, c in enumerate(CONTROLLERS):
        ax.bar([i + j * width for i in range(len(labels))], values[c], width, label=LABELS[c])
    ax.set_xticks([i + width * (len(CONTROLLERS) - 1) / 2 for i in range(len(labels))], labels)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "scripts" / "report")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated time per run, s")
    parser.add_argument("--seeds", type=int, default=2, help="noise seeds per value (same seeds for every controller)")
    parser.add_argument("--policy", type=Path, default=POLICY, help="the learned policy's weights (.npz)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    base = base_config(args.duration, args.policy)
    report = ["# Robustness: the paper's controller against Quanser's LQR and a learned policy", ""]
    report += [
        f"Regenerated by `python scripts/robustness_study.py` ({args.seeds} noise seeds, {args.duration:g} s runs). Every run",
        "starts at rest and tracks the paper's experiment references (10 sin(0.5 t) deg on pitch or on roll, a 10 deg",
        "step on the other tilt axis) with 10 % quaternion noise and 8192-count encoders unless the axis changes them.",
        f"A run is *broken* when it faults, diverges or its max error angle after 4 s exceeds {LIMIT_DEG:g} deg; RMS is over",
        "t >= 10 s, max over t >= 4 s (both the worst over scenarios and seeds), sat the mean fraction of periods with a",
        f"motor at 24 V. The LQR is Quanser's design as setup_lab_hover.m ships it, Q = {_diag(base.lqr.q_diag)}, R = {_diag(base.lqr.r_diag)},",
        f"V_bias = {base.lqr.bias_voltage:g} V (the twin's defaults), on the twin's V^2 thrust. The policy is the MLP of",
        f"`{Path(base.policy.weights).relative_to(ROOT) if Path(base.policy.weights).is_relative_to(ROOT) else base.policy.weights}` "
        "(PPO in the twin, scripts/train_policy.py; docs/policy.md).",
        "",
        MACHINE_NOTE,
        "",
    ]
    headline: list[tuple[str, str, str]] = []

    # the unchanged configuration: a controller already broken here breaks at the first value of every
    # axis below whose first value is "no change", which says nothing about that axis
    nominal = run_axis(base, "sensor.noise", (base.sensor.noise,), args.seeds)
    nominal = {c: nominal[(c, base.sensor.noise)] for c in CONTROLLERS}
    report += ["## Without any change", "",
               "| | " + " | ".join(f"{c}: RMS / max / sat" for c in CONTROLLERS) + " |", "|---|" + "---|" * len(CONTROLLERS),
               "| nominal | " + " | ".join(f"{nominal[c]['rms']:.2f} / {nominal[c]['max']:.2f} deg / {100 * nominal[c]['sat']:.1f} %"
                                        + (BROKEN if nominal[c]["broken"] else "") for c in CONTROLLERS) + " |", ""]  # fmt: skip
    for c in CONTROLLERS:
        if nominal[c]["broken"]:
            report.append(f"{c} is broken without any change (max error {nominal[c]['max']:.2f} deg{MACHINE_DEPENDENT} after 4 s): below, each axis")
            report.append("that starts from the unchanged configuration reports it as such, not as a breaking point.")
            report.append("")

    # (a) B scale
    scale = {}
    for c in CONTROLLERS:
        scale[c] = scale_sweep(dataclasses.replace(RunConfig(), controller=ControllerParams(c), policy=base.policy), coarse=(0.5, 1, 2, 4, 8, 16, 32, 60), refine=2)
    report += ["## (a) Input-gain uncertainty: B scaled by 0.5 .. 60", "",
               "The paper's family (roll = pitch = yaw = 5..25 deg, pitch and roll tracking, 10 % noise), criterion of",
               "`check-gains`: every run completes with its error below 5 deg over the last quarter.", "",
               "| B factor | " + " | ".join(CONTROLLERS) + " |", "|---|" + "---|" * len(CONTROLLERS)]  # fmt: skip
    factors = sorted(set().union(*(scale[c].factors for c in CONTROLLERS)))
    for f in factors:
        cells = []
        for c in CONTROLLERS:
            s = scale[c]
            if f in s.factors:
                i = s.factors.index(f)
                cells.append(f"{'converged' if s.converged[i] else 'fails' + MACHINE_DEPENDENT} ({s.worst_error_deg[i]:.2f} deg)")
            else:
                cells.append("-")
        report.append(f"| {f:.3g} | " + " | ".join(cells) + " |")
    for c in CONTROLLERS:
        s = scale[c]
        rng = "none" if math.isnan(s.smallest) else f"{s.smallest:.3g} .. {s.largest:.3g}"
        report.append(f"\n{c}: converges for B factors {rng} of those tried.")
    plot_scale(args.out / "robustness_a_b_scale.png", scale)
    report += ["", "![(a) B scale](robustness_a_b_scale.png)", ""]
    headline.append(("B scale range (converged)", *(("none" if math.isnan(scale[c].smallest) else f"{scale[c].smallest:.3g} .. {scale[c].largest:.3g}") for c in CONTROLLERS)))
    report.append("")

    axes_spec = [
        ("b", "(b) Measurement noise", "sensor.noise", (0.0, 0.025, 0.05, 0.1, 0.15, 0.2), "", "relative quaternion noise sigma", False),
        ("d", "(d) Gusts (Ornstein-Uhlenbeck, T = 0.5 s)", "disturbance.gust_std", tuple((s, s, s) for s in (0.0, 0.02, 0.05, 0.1, 0.2, 0.4)), "N m", "gust std per axis [N m]", False),
        # beyond the 0..10 periods and 0..50 ms asked for, until something breaks
        ("f", "(f) Measurement delay", "faults.sensor_delay_periods", (0, 1, 2, 3, 5, 7, 10, 15, 20, 30, 50), "periods", "delay [control periods of 2 ms]", False),
        ("g", "(g) Motor lag", "plant.motor_time_constant", (0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2), "s", "motor time constant [s]", False),
    ]
    for tag, title, key, values, unit, xlabel, log in axes_spec:
        b = dataclasses.replace(base, disturbance=dataclasses.replace(base.disturbance, gust_time_constant=0.5)) if tag == "d" else base
        table = run_axis(b, key, values, args.seeds)
        report += [f"## {title}", ""] + axis_table(key, unit, values, table)
        from_nominal = tag != "b"  # every axis but the noise starts from the unchanged configuration
        for c in CONTROLLERS:
            bp = breaking_point(table, c, values)
            if from_nominal and nominal[c]["broken"]:
                report.append(f"\n{c}: broken without any change.")
            else:
                report.append(f"\n{c}: breaks at {key} = {bp if bp is not None else 'none of the values tried'}.")
        last = values[-1][0] if isinstance(values[-1], tuple) else values[-1]
        cells = []
        for c in CONTROLLERS:
            bp = breaking_point(table, c, values)
            bp = bp[0] if isinstance(bp, tuple) else bp
            if from_nominal and nominal[c]["broken"]:
                cells.append("broken without any change")
            else:
                cells.append(f"breaks at {bp:g} {unit}".rstrip() if bp is not None else f"holds to {last:g} {unit}".rstrip())
        headline.append((title[4:], *cells))
        xs = [v[0] if isinstance(v, tuple) else v for v in values]
        keyed = {(c, x): table[(c, v)] for c in CONTROLLERS for v, x in zip(values, xs)}
        name = f"robustness_{tag}_{key.split('.')[-1]}.png"
        plot_axis(args.out / name, title, xlabel, xs, keyed, log)
        report += ["", f"![{title}]({name})", ""]

    # (c) constant body torques, bisected
    report += ["## (c) Constant body torque until the run breaks", "",
               "Torque on one body axis for the whole run; the largest torque held and the smallest that broke a run",
               f"(grid {', '.join(map(str, TORQUE_GRID[1:]))} N m, then {BISECTIONS} bisections).", "",
               "| axis | " + " | ".join(f"{c}: held / broke at" for c in CONTROLLERS) + " |", "|---|" + "---|" * len(CONTROLLERS)]  # fmt: skip
    torque_rows = {}
    for axis, name in enumerate(("x (roll)", "y (pitch)", "z (yaw)")):
        cells = []
        for c in CONTROLLERS:
            held, broke = torque_break(base, c, axis, args.seeds)
            torque_rows[(c, axis)] = (held, broke)
            cells.append("broken without any torque" if math.isnan(held) else f"{held:.3g} / {broke:.3g} N m")
        report.append(f"| {name} | " + " | ".join(cells) + " |")
        headline.append((f"body torque {name} held", *(_held(torque_rows[(c, axis)][0]) for c in CONTROLLERS)))
    plot_bars(args.out / "robustness_c_torque.png", "(c) Largest constant body torque held [N m]", ("x (roll)", "y (pitch)", "z (yaw)"),
              {c: [torque_rows[(c, a)][0] for a in range(3)] for c in CONTROLLERS})  # fmt: skip
    report += ["", "![(c) torques](robustness_c_torque.png)", ""]

    # (e) one motor at 50 % from t = 5 s
    report += ["## (e) One motor at 50 % thrust and drag torque from t = 5 s", ""]
    motor_base = dataclasses.replace(base, faults=dataclasses.replace(base.faults, motor_efficiency=0.5, motor_fault_time=5.0))
    table = run_axis(motor_base, "faults.motor", (0, 1, 2, 3, 4), args.seeds)
    report += axis_table("faults.motor (0: none)", "", (0, 1, 2, 3, 4), table)
    worst = {c: max(table[(c, m)]["max"] for m in (1, 2, 3, 4)) for c in CONTROLLERS}
    plot_bars(args.out / "robustness_e_motor.png", "(e) Max error after 4 s, one motor at 50 % from 5 s [deg]", ("none", "1", "2", "3", "4"),
              {c: [table[(c, m)]["max"] for m in (0, 1, 2, 3, 4)] for c in CONTROLLERS})  # fmt: skip
    report += ["", "![(e) motor fault](robustness_e_motor.png)"]
    worst_broken = {c: any(table[(c, m)]["broken"] for m in (1, 2, 3, 4)) for c in CONTROLLERS}
    headline.append(("worst max error, a motor at 50 %", *(f"{worst[c]:.2f} deg" + (MACHINE_DEPENDENT if worst_broken[c] else "") for c in CONTROLLERS)))
    report.append("")

    # verdict
    report += ["## Headline", "", "| test | " + " | ".join(CONTROLLERS) + " |", "|---|" + "---|" * len(CONTROLLERS)]
    report += [f"| {name} | " + " | ".join(cells) + " |" for name, *cells in headline]
    report += ["", "## Where the paper's controller is better, and where it is not", ""]
    report += verdict(headline, scale, torque_rows)
    wall = time.perf_counter() - start
    report += ["", f"The whole study took {wall:.0f} s on this machine ({(wall / 60):.1f} min)."]
    write_text(args.out / "robustness.md", "\n".join(report) + "\n")
    print("\n".join(report))
    return 0


def verdict(headline, scale, torque_rows) -> list[str]:
    """Plain statements from the figures above (each computed, none written by hand)."""
    lines = []
    p, q = scale["paper"], scale["lqr"]
    if not math.isnan(p.smallest) and not math.isnan(q.smallest):
        wider = "paper" if (p.largest / p.smallest) > (q.largest / q.smallest) else "lqr"
        lines.append(f"- Input-gain uncertainty: the {wider} controller converges over the wider range of B factors "
                     f"(paper {p.smallest:.3g}..{p.largest:.3g}, LQR {q.smallest:.3g}..{q.largest:.3g}).")  # fmt: skip
    for axis, name in enumerate(("x", "y", "z")):
        hp, hq = torque_rows[("paper", axis)][0], torque_rows[("lqr", axis)][0]
        if math.isnan(hp) or math.isnan(hq):
            lines.append(f"- Constant torque about {name}: paper {_held(hp)}, LQR {_held(hq)}.")
            continue
        better = "paper" if hp > hq else ("LQR" if hq > hp else "neither")
        lines.append(f"- Constant torque about {name}: {better} holds more (paper {hp:.3g} N m, LQR {hq:.3g} N m).")
    for name, cp, cq, *others in headline[1:]:
        if name.startswith("body torque") or name.startswith("B scale"):
            continue
        lines.append(f"- {name}: paper {cp}, LQR {cq}" + "".join(f", {c} {v}" for c, v in zip(CONTROLLERS[2:], others)) + ".")
    for axis, name in enumerate(("x", "y", "z")):
        for c in CONTROLLERS[2:]:
            lines.append(f"- Constant torque about {name}: {c} {_held(torque_rows[(c, axis)][0])}.")
    for c in CONTROLLERS[2:]:
        s = scale[c]
        lines.append(f"- Input-gain uncertainty: {c} converges for B factors "
                     + ("none" if math.isnan(s.smallest) else f"{s.smallest:.3g}..{s.largest:.3g}") + ".")  # fmt: skip
    return lines


if __name__ == "__main__":
    sys.exit(main())
