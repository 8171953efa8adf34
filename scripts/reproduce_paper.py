#!/usr/bin/env python3
"""The paper's simulation study and experiment scenarios on the twin: Rerun recordings, PNG
figures in the paper's layout and a Markdown report that puts each claim beside the measured figure.

    python scripts/reproduce_paper.py [--out scripts/report] [--no-grid] [--no-gains] [--no-rerun]

- Figs. 1-4 (simulation study): roll = pitch = yaw = 5..25 deg, pitch tracking (Figs. 1-2) and roll
  tracking (Figs. 3-4) of 10 sin(0.5 t) deg, 10 % noise on the measured quaternion.
- Figs. 6-9 (experiment): from rest, the same sinusoid on pitch (roll) plus a 10 deg step on the
  other tilt angle; on the test bed the only measurement error is the 8192-count encoders, so
  these runs have no added noise.
- The paper's family on the full grid (125 initial conditions x 2 scenarios) and ``check-gains``.

Writes into ``--out`` (default ``scripts/report/``): ``paper_reproduction.md``, ``fig*.png`` and
``recordings/fig*.rrd`` (one recording per figure pair, every run of it overlaid; not committed:
*.rrd is ignored). The report is regenerated from scratch on every run; every number in it is
measured by this script.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hover_twin.files import save_figure, write_text  # noqa: E402
from hover_twin.core.batch import run_batch  # noqa: E402
from hover_twin.controllers.paper_gains import analyse  # noqa: E402
from hover_twin.sweep.scale import scale_sweep  # noqa: E402
from hover_twin.metrics import compute  # noqa: E402
from hover_twin.params import AXES, RunConfig, ScenarioParams  # noqa: E402
from hover_twin.sweep import PAPER_ANGLES, PAPER_SCENARIOS, SweepRequest, SweepSettings, execute, plan  # noqa: E402

BAND_DEG = 2.0  # per-axis settling band
CLAIM_S = 4.0  # "effective tracking of the desired commands within 4 seconds"

FIGURES = {
    # key: (scenario, initial angles, noise?, (angles figure, voltages figure), title)
    "sim-pitch": ("pitch", PAPER_ANGLES, True, (1, 2), "Simulation, pitch tracking"),
    "sim-roll": ("roll", PAPER_ANGLES, True, (3, 4), "Simulation, roll tracking"),
    "exp-pitch": ("pitch-experiment", (0.0,), False, (6, 7), "Experiment scenario, pitch tracking + 10 deg roll step"),
    "exp-roll": ("roll-experiment", (0.0,), False, (8, 9), "Experiment scenario, roll tracking + 10 deg pitch step"),
}


def configs_for(key: str, base: RunConfig) -> list[RunConfig]:
    scenario, angles, noise, _, _ = FIGURES[key]
    out = []
    for a in angles:
        c = dataclasses.replace(base, scenario=ScenarioParams.preset(scenario, initial_euler_deg=(a, a, a), duration=base.scenario.duration))
        if not noise:
            c = dataclasses.replace(c, sensor=dataclasses.replace(c.sensor, noise=0.0))
        out.append(c)
    return out


def axis_settling(result, band: float = BAND_DEG) -> tuple[float, float, float]:
    """Per axis, the time from which |Euler error| stays within ``band`` (nan: still outside at the end)."""
    err = np.abs(result.euler_error_deg)
    t = result.time_s
    out = []
    for i in range(3):
        outside = np.nonzero(err[:, i] > band)[0]
        if outside.size == 0:
            out.append(0.0)
        elif outside[-1] == result.n - 1:
            out.append(math.nan)
        else:
            out.append(float(t[outside[-1] + 1]))
    return tuple(out)  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------- figures


def plot_pair(key: str, results, folder: Path) -> tuple[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, angles, _, (fa, fv), title = FIGURES[key]
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, len(results)))
    names = []
    # angles: roll, pitch, yaw
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 6.0), sharex=True)
    for r, a, col in zip(results, angles, colors):
        for i, ax in enumerate(axes):
            ax.plot(r.time_s, r.euler_deg[:, i], color=col, lw=0.9, label=f"{a:g} deg" if i == 0 else None)
    r0 = results[0]
    for i, ax in enumerate(axes):
        ax.plot(r0.time_s, r0.euler_des_deg[:, i], "k--", lw=0.8, label="desired" if i == 0 else None)
        ax.set_ylabel(f"{AXES[i]} [deg]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=min(6, len(results) + 1), loc="upper right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Fig. {fa} (twin): {title}", fontsize=10)
    fig.tight_layout()
    name = f"fig{fa}_{key}_angles.png"
    save_figure(fig, folder / name, dpi=72)
    plt.close(fig)
    names.append(name)
    # voltages V1..V4
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 6.4), sharex=True)
    vmax = r0.config.actuator.max_voltage
    for r, a, col in zip(results, angles, colors):
        for i, ax in enumerate(axes):
            ax.plot(r.time_s, r.voltage_V[:, i], color=col, lw=0.8, label=f"{a:g} deg" if i == 0 else None)
    for i, ax in enumerate(axes):
        if math.isfinite(vmax):
            ax.axhline(vmax, color="r", lw=0.8, ls=":")
        ax.set_ylabel(f"V{i + 1} [V]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=min(6, len(results)), loc="upper right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Fig. {fv} (twin): {title}, motor voltages (red: {vmax:g} V limit)", fontsize=10)
    fig.tight_layout()
    name = f"fig{fv}_{key}_voltages.png"
    save_figure(fig, folder / name, dpi=72)
    plt.close(fig)
    names.append(name)
    return names[0], names[1]


def record_pair(key: str, results, path: Path) -> None:
    """Every run of a figure pair overlaid in one recording: angles/<axis>/<run>, voltages/V<i>/<run>."""
    import rerun as rr
    import rerun.blueprint as rrb

    _, angles, _, (fa, fv), title = FIGURES[key]
    rec = rr.RecordingStream("hover_twin", recording_id=f"paper-{key}")
    rec.send_recording_name(f"Figs. {fa}-{fv}: {title}")
    views = [rrb.TimeSeriesView(origin=f"angles/{a}", name=f"{a} [deg]") for a in AXES]
    views += [rrb.TimeSeriesView(origin=f"voltages/V{i}", name=f"V{i} [V]") for i in range(1, 5)]
    bp = rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*views[:3]), rrb.Vertical(*views[3:])))
    path.parent.mkdir(parents=True, exist_ok=True)
    rec.save(str(path), default_blueprint=bp)
    for r, a in zip(results, angles):
        run = f"ic_{a:g}deg".replace(".", "p")
        times = [rr.TimeColumn("sim_time", duration=r.time_s)]
        for i, axis in enumerate(AXES):
            rec.send_columns(f"angles/{axis}/{run}", indexes=times, columns=rr.Scalars.columns(scalars=r.euler_deg[:, i]))
        for i in range(4):
            rec.send_columns(f"voltages/V{i + 1}/{run}", indexes=times, columns=rr.Scalars.columns(scalars=r.voltage_V[:, i]))
    r0 = results[0]
    times = [rr.TimeColumn("sim_time", duration=r0.time_s)]
    for i, axis in enumerate(AXES):
        rec.log(f"angles/{axis}/desired", rr.SeriesLines(colors=[[0, 0, 0]], names=["desired"]), static=True)
        rec.send_columns(f"angles/{axis}/desired", indexes=times, columns=rr.Scalars.columns(scalars=r0.euler_des_deg[:, i]))
    rec.flush()
    rec.disconnect()


# ---------------------------------------------------------------------------------------------- report


def fmt(v: float, digits: int = 2) -> str:
    return "never (still outside at 20 s)" if isinstance(v, float) and math.isnan(v) else f"{v:.{digits}f}"


def verdict(ok: bool) -> str:
    return "agrees" if ok else "**disagrees**"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "scripts" / "report")
    parser.add_argument("--no-grid", action="store_true", help="skip the full 125 x 2 grid")
    parser.add_argument("--no-gains", action="store_true", help="skip the B scale sweep of check-gains")
    parser.add_argument("--no-rerun", action="store_true", help="no .rrd recordings")
    args = parser.parse_args(argv)
    folder: Path = args.out
    folder.mkdir(parents=True, exist_ok=True)
    base = RunConfig()

    keys = list(FIGURES)
    all_configs = [c for k in keys for c in configs_for(k, base)]
    all_results = run_batch(all_configs)
    by_key, i = {}, 0
    for k in keys:
        n = len(FIGURES[k][1])
        by_key[k] = all_results[i : i + n]
        i += n

    pngs = {}
    for k in keys:
        pngs[k] = plot_pair(k, by_key[k], folder)
        if not args.no_rerun:
            fa, fv = FIGURES[k][3]
            record_pair(k, by_key[k], folder / "recordings" / f"fig{fa}-{fv}_{k}.rrd")

    md: list[str] = []
    md.append("# The paper's study on the twin\n")
    md.append(
        "Generated by `scripts/reproduce_paper.py` (do not edit by hand). Twin defaults throughout: "
        "Table 1 plant and estimates, paper gains, 1 kHz physics / 500 Hz control, 8192-count encoders, "
        "V_b = 2 V, V_max = 24 V, J_r = 3e-5 kg m^2, 37.5 deg tilt limit, 20 s per run, noise seed 0. "
        "Figures: roll/pitch/yaw and V1..V4 against time, one line per initial condition, in the layout "
        "of the paper's Figs. 1-4 and 6-9. The Rerun recordings (every run of a figure pair overlaid) "
        "are written to `recordings/` beside this file (not committed).\n"
    )

    # -------- simulation study
    md.append("## Simulation study (Figs. 1-4)\n")
    md.append("Initial roll = pitch = yaw = 5..25 deg, rates and filters 0, 10 sin(0.5 t) deg on pitch (Figs. 1-2) or roll (Figs. 3-4), 10 % noise.\n")
    rows_sim = []
    worst_yaw_settle, worst_tilt_settle, any_sat, max_v = 0.0, 0.0, [], 0.0
    for k in ("sim-pitch", "sim-roll"):
        for r, a in zip(by_key[k], FIGURES[k][1]):
            m = compute(r)
            st = axis_settling(r)
            tilt = max(st[0], st[1]) if not any(math.isnan(x) for x in st[:2]) else math.nan
            worst_tilt_settle = max(worst_tilt_settle, tilt) if not math.isnan(tilt) else math.nan
            worst_yaw_settle = math.nan if math.isnan(st[2]) or math.isnan(worst_yaw_settle) else max(worst_yaw_settle, st[2])
            max_v = max(max_v, m.max_voltage_V)
            if m.saturated_fraction > 0:
                first = next((t for t, text in r.events if "V_max" in text), math.nan)
                any_sat.append((k, a, m.saturated_fraction, first))
            rows_sim.append((k, a, r, m, st))
    md.append("| scenario | initial (deg) | status | roll / pitch / yaw within 2 deg from (s) | max error angle t >= 4 s (deg) | RMS t >= 10 s (deg) | V min / max (V) | periods at 24 V |")
    md.append("|---|---|---|---|---|---|---|---|")
    for k, a, r, m, st in rows_sim:
        md.append(
            f"| {FIGURES[k][0]} | {a:g} | {r.status.value} | {' / '.join(fmt(x) for x in st)} | {m.max_error_deg:.2f} | "
            f"{m.rms_error_deg:.2f} | {m.min_voltage_V:.2f} / {m.max_voltage_V:.2f} | {100 * m.saturated_fraction:.2f} % |"
        )
    md.append("")
    for k in ("sim-pitch", "sim-roll"):
        fa_png, fv_png = pngs[k]
        md.append(f"![{FIGURES[k][4]}: angles]({fa_png})\n![{FIGURES[k][4]}: voltages]({fv_png})\n")

    # -------- experiment scenarios
    md.append("## Experiment scenarios (Figs. 6-9)\n")
    md.append("From rest (angles, rates and filters 0), 10 sin(0.5 t) deg on pitch (roll) plus a 10 deg step on roll (pitch) from t = 0; encoder quantisation only, no added noise.\n")
    md.append("| scenario | status | roll / pitch / yaw within 2 deg from (s) | max error angle t >= 4 s (deg) | RMS t >= 10 s (deg) | V min / max (V) | periods at 24 V |")
    md.append("|---|---|---|---|---|---|---|")
    exp_max_v, exp_sat = 0.0, 0.0
    exp_rows = []
    for k in ("exp-pitch", "exp-roll"):
        r = by_key[k][0]
        m = compute(r)
        st = axis_settling(r)
        exp_rows.append((k, r, m, st))
        exp_max_v = max(exp_max_v, m.max_voltage_V)
        exp_sat = max(exp_sat, m.saturated_fraction)
        md.append(
            f"| {FIGURES[k][0]} | {r.status.value} | {' / '.join(fmt(x) for x in st)} | {m.max_error_deg:.2f} | {m.rms_error_deg:.2f} | "
            f"{m.min_voltage_V:.2f} / {m.max_voltage_V:.2f} | {100 * m.saturated_fraction:.2f} % |"
        )
    md.append("")
    for k in ("exp-pitch", "exp-roll"):
        fa_png, fv_png = pngs[k]
        md.append(f"![{FIGURES[k][4]}: angles]({fa_png})\n![{FIGURES[k][4]}: voltages]({fv_png})\n")

    # -------- full grid
    grid_line = None
    if not args.no_grid:
        specs = plan(SweepRequest(base, SweepSettings(), ics="grid", angles=PAPER_ANGLES, scenarios=PAPER_SCENARIOS))
        grid = execute(specs, workers=0)
        n = len(grid)
        completed = sum(r["status"] == "completed" for r in grid)
        conv = sum(r["converged"] for r in grid)
        sat = sum(r["saturated"] for r in grid)
        worst = max(grid, key=lambda r: r["max_error_deg"])
        worst_sat = max(grid, key=lambda r: r["saturated_fraction"])
        md.append("## The full grid (every combination of 5..25 deg, both scenarios: 250 runs)\n")
        md.append("| figure | value |\n|---|---|")
        md.append(f"| runs completed | {completed} of {n} |")
        md.append(f"| converged (error angle < 5 deg over t >= 15 s) | {conv} of {n} |")
        md.append(f"| runs with a motor at 24 V | {sat} of {n} (at most {100 * worst_sat['saturated_fraction']:.2f} % of the periods, run from ({worst_sat['roll0_deg']:g}, {worst_sat['pitch0_deg']:g}, {worst_sat['yaw0_deg']:g}) deg, {worst_sat['scenario']}) |")
        for key, label in (("max_error_deg", "max error angle, t >= 4 s"), ("rms_error_deg", "RMS error angle, t >= 10 s"), ("max_yaw_error_deg", "max yaw error, t >= 4 s"), ("tail_max_error_deg", "max error angle, t >= 15 s")):
            vals = np.array([r[key] for r in grid])
            md.append(f"| {label}: median / p90 / max | {np.median(vals):.2f} / {np.percentile(vals, 90):.2f} / {vals.max():.2f} deg |")
        md.append(f"| worst run | ({worst['roll0_deg']:g}, {worst['pitch0_deg']:g}, {worst['yaw0_deg']:g}) deg, {worst['scenario']}: {worst['max_error_deg']:.2f} deg |")
        md.append("")
        grid_line = (completed, n, sat)

    # -------- gains
    a = analyse(base)
    md.append("## Gain condition (43) and Assumption 2 (`hover-twin check-gains`)\n")
    md.append("| figure | value |\n|---|---|")
    md.append(f"| Lambda = B B_hat^-1 | diag({', '.join(f'{v:.5f}' for v in a.lam)}) |")
    md.append(f"| eigenvalues of Lambda^-1 k | {', '.join(f'{v:.4f}' for v in a.lam_inv_k)} |")
    md.append(f"| left side of (43) | {a.lambda_min_lam_inv_k:.4f} x {a.lambda_min_alpha:g} / ({a.lambda_max_k:g} + {a.lambda_max_alpha:g}) = {a.lhs:.4f} |")
    md.append(f"| largest epsilon (43) admits | {a.epsilon_max:.3f}; with Assumption 2 (epsilon < 1): {a.epsilon_admitted:g} |")
    md.append(f"| Assumption 2 region (epsilon -> {a.epsilon_admitted:g}) | error angle < {a.region_any_axis_deg:.2f} deg about any axis, < {a.region_single_axis_deg:.2f} deg about a body axis |")
    md.append(f"| epsilon needed by the 25 deg start | {a.epsilon_needed:.4f}: (43) {'holds' if a.holds else 'does not hold'} |")
    s_max_43 = 4 * a.lhs / a.epsilon_needed  # (43) scales as 1/s with B times s
    md.append(f"| B scale factor up to which (43) still holds for that epsilon | {s_max_43:.2f} (Lambda^-1 k scales as 1/s; no lower limit) |")
    scale = None
    if not args.no_gains:
        scale = scale_sweep(base, workers=0)
        md.append(f"| B scale factors for which the family (diagonal 5..25 deg, both scenarios) converges | {scale.smallest:.3g} to {scale.largest:.3g} (fails at {scale.bracket_low:.3g} and {scale.bracket_high:.3g}; {scale.runs} runs) |")
    md.append("")

    # -------- claims
    md.append("## The paper's claims beside the twin\n")
    md.append("| the paper | the twin | verdict |\n|---|---|---|")
    tilt_ok = not math.isnan(worst_tilt_settle) and worst_tilt_settle <= CLAIM_S
    yaw_ok = not math.isnan(worst_yaw_settle) and worst_yaw_settle <= CLAIM_S
    yaw_25 = [st[2] for k, a_, r, m, st in rows_sim if a_ == 25.0]
    md.append(
        f"| Figs. 1 and 3: effective tracking within 4 s for 5..25 deg starts | roll and pitch within {BAND_DEG:g} deg from at most "
        f"{fmt(worst_tilt_settle)} s | {verdict(tilt_ok)} |"
    )
    md.append(
        f"| (same claim, yaw) | yaw within {BAND_DEG:g} deg from at most {fmt(worst_yaw_settle)} s; from the 25 deg starts "
        f"{' and '.join(fmt(v) for v in yaw_25)} s: yaw converges far slower than 4 s (Lambda = 0.1 on yaw, k = 0.7) | {verdict(yaw_ok)} |"
    )
    sat_text = ", ".join(f"{FIGURES[k][0]} {a_:g} deg: {100 * f:.2f} % of the periods, first at t = {t:.3f} s" for k, a_, f, t in any_sat) or "none"
    md.append(
        f"| Figs. 2 and 4: the voltage constraint is respected; none of the scenarios exhibits control saturation | "
        f"max voltage {max_v:.2f} V; runs at the 24 V limit: {sat_text} | {verdict(not any_sat)} |"
    )
    vmin = min(m.min_voltage_V for _, _, _, m, _ in rows_sim)
    md.append(f"| Eq. (6): every V_i >= V_b | smallest voltage in the study {vmin:.3f} V (V_b = 2 V) | {verdict(vmin >= 2.0 - 1e-9)} |")
    exp_err = max(m.max_error_deg for _, _, m, _ in exp_rows)
    md.append(
        f"| Figs. 7 and 9: commanded voltages within reasonable limits | max {exp_max_v:.2f} V, {100 * exp_sat:.2f} % of the periods at 24 V | "
        f"{verdict(exp_sat == 0.0)} |"
    )
    exp_ok = all(r.status.value == "completed" for _, r, _, _ in exp_rows)
    md.append(f"| Figs. 6 and 8: the controller stabilises the test bed and tracks | max error angle for t >= 4 s {exp_err:.2f} deg, both runs completed | {verdict(exp_ok)} |")
    if grid_line:
        completed, n, sat = grid_line
        md.append(f"| a wide range of initial conditions (Monte Carlo-esque family) | full grid: {completed} of {n} runs completed, {sat} of them touch 24 V | {verdict(completed == n)} (saturation: {verdict(sat == 0)}) |")
    md.append(f"| (43) holds for the paper's gains, given Assumption 2 | left side {a.lhs:.3f} > epsilon/4 for every epsilon < 1 | {verdict(a.holds)} |")
    if scale is not None:
        md.append(
            f"| Remark 3: (43) bounds the mismatch of B and B_hat that can be tolerated (sufficient, not necessary) | (43) with the 25 deg epsilon "
            f"allows B up to {s_max_43:.1f}x nominal and any smaller B; the twin converges (5 deg over t >= 15 s) from {scale.smallest:.3g}x to "
            f"{scale.largest:.3g}x: beyond the sufficient bound upwards (as Remark 3 says it may), but it fails to converge within 20 s when the true B is "
            f"only {100 * (1 - scale.bracket_low):.0f} % weaker than nominal, which (43) does not predict (it speaks of asymptotic convergence, not of its rate) | "
            f"{verdict(scale.largest >= s_max_43)} upwards; **disagrees** downwards |"
        )
    md.append("")
    md.append(
        "Notes: 'within 2 deg from' is the time after which the per-axis Euler error stays inside 2 deg until the end of the 20 s run. "
        "The yaw axis carries the largest mismatch (Lambda = 0.1 against 0.167 on roll and pitch) and the smallest gain (k = 0.7), "
        "and its error decays over tens of seconds; the paper's text says nothing about the yaw response beyond the 4 s claim.\n"
    )
    write_text(folder / "paper_reproduction.md", "\n".join(md))
    print(f"wrote {folder / 'paper_reproduction.md'} and {sum(len(v) for v in pngs.values())} figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
