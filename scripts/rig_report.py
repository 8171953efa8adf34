"""The twin against a real rig: the table and figure of docs/real-rig.md, from a QUARC folder.

    python scripts/rig_report.py RIG_FOLDER [--config scripts/rig/quanser-sample.toml] [--split 5]

1. the default twin (only the rig's controller configured) against the whole log;
2. identify on the whole log with its default for a QUARC folder (--fit auto: the keys chosen by blocked
   cross-validation), the parameters a lab would use, written as scripts/rig/fitted.toml;
3. the base keys and the selected keys, each fitted on the first SPLIT seconds alone and compared on the
   rest: a prediction of moves the fit did not see.

Writes scripts/report/rig.md, scripts/report/rig.png (the selected keys of step 3 on the held-out part) and
scripts/rig/fitted.toml; prints the report.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from hover_twin.compare import compare_log  # noqa: E402
from hover_twin.compare.figure import write_figure  # noqa: E402
from hover_twin.config import load_config  # noqa: E402
from hover_twin.files import write_text  # noqa: E402
from hover_twin.cli.identify import progress_bar  # noqa: E402
from hover_twin.identify import AUTO, RIG_KEYS, identify_plant  # noqa: E402
from hover_twin.identify.record import fitted_toml  # noqa: E402
from hover_twin.identify.closed_loop import fit_closed_loop  # noqa: E402
from hover_twin.identify.parameters import Parameterization  # noqa: E402
from hover_twin.identify.selection import format_selection  # noqa: E402
from hover_twin.logs import read_log  # noqa: E402

AXES = ("roll", "pitch", "yaw")


def row(label: str, values) -> str:
    return f"| {label} | " + " | ".join(f"{v:.2f}" for v in values) + " |"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, help="a QUARC folder of the rig")
    p.add_argument("--config", type=Path, default=HERE / "rig" / "quanser-sample.toml", help="the rig's controller and sensor")
    p.add_argument("--split", type=float, default=5.0, help="fit on the first SPLIT s, predict the rest")
    p.add_argument("--out", type=Path, default=HERE / "report", help="folder of rig.md and rig.png")
    args = p.parse_args(argv)

    log = read_log(args.log)
    base = load_config(args.config)
    progress = progress_bar()
    duration = log.n * log.dt
    lines = [
        f"# The twin against a real rig: {log.path.name}",
        "",
        f"Regenerate: `python scripts/rig_report.py {log.path.name} --config {args.config.name} --split {args.split:g}`.",
        f"The log: {log.n} rows, {duration:g} s at {1 / log.dt:.4g} Hz. Controller: {base.controller.name} "
        f"(Q = diag({', '.join(f'{q:g}' for q in base.lqr.q_diag)}), V_bias = {base.lqr.bias_voltage:g} V).",
        "",
        "Closed-loop replay of the log's references from its first attitude; per-axis RMS difference of the "
        "twin's encoder angles to the rig's (deg):",
        "",
        "| twin | part | roll | pitch | yaw |",
        "|---|---|---|---|---|",
    ]
    default = compare_log(log, base, horizons_s=())
    lines.append(row(f"default | whole log (0-{duration:g} s)", default.rms_deg()))
    lines.append(row(f"default | {args.split:g}-{duration:g} s", compare_log(log, base, from_s=args.split, horizons_s=()).rms_deg(True)))

    # the keys: chosen by blocked cross-validation on the whole log (identify's default for a QUARC folder)
    t0 = time.perf_counter()
    whole = identify_plant(log, base, AUTO, progress=progress)
    fit_whole_s = time.perf_counter() - t0
    selected = whole.result.parameterization
    fitted_whole = dataclasses.replace(base, plant=whole.result.plant)

    # a prediction: each key set fitted on the first part alone, judged on the rest (unlike it: other moves)
    held = None
    first = {}
    for label, keys, fixed in (("base keys", RIG_KEYS, frozenset()), ("selected keys", selected.keys, selected.fixed)):
        t1 = time.perf_counter()
        p = Parameterization(base.plant, keys, fixed)
        fit = fit_closed_loop(log, base, p, fit_s=args.split)
        first[label] = (fit, time.perf_counter() - t1)
        twin = dataclasses.replace(base, plant=fit.plant)
        c = compare_log(log, twin, from_s=args.split, horizons_s=() if label == "base keys" else (0.1, 0.5, 2.0))
        lines.append(row(f"{label}, fitted on 0-{args.split:g} s | 0-{args.split:g} s (fitted)", compare_log(log.head(args.split), twin, horizons_s=()).rms_deg()))
        lines.append(row(f"{label}, fitted on 0-{args.split:g} s | **{args.split:g}-{duration:g} s (held out)**", c.rms_deg(True)))
        if label == "selected keys":
            held = c
    lines.append(row(f"selected keys, fitted on 0-{duration:g} s | whole log (fitted)", compare_log(log, fitted_whole, horizons_s=()).rms_deg()))
    rig_zero, twin_zero = held.zero_voltage_fraction()
    lines += [
        "",
        f"Motor-periods at 0 V: rig {100 * rig_zero:.1f} %, default twin {100 * default.zero_voltage_fraction()[1]:.1f} %, "
        f"fitted twin {100 * twin_zero:.1f} %. Controller check (the configured controller fed the logged angles, "
        "against the logged voltages, RMS per rotor V1..V4): " + ", ".join(f"{v:.2f}" for v in held.controller_rms_V()) + " V.",
        "",
        "## The keys, chosen by prediction",
        "",
        "```",
        format_selection(whole.selection),
        "```",
        "",
        f"Fitted keys of the selected set (95 % intervals), on the first {args.split:g} s and on the whole log:",
        "",
        f"| key | unit | fitted on 0-{args.split:g} s | fitted on 0-{duration:g} s |",
        "|---|---|---|---|",
    ]
    part = first["selected keys"][0]
    for name, unit, e1, h1, e2, h2 in zip(
        whole.result.names, whole.result.parameterization.units, part.estimate, part.half_width,
        whole.result.estimate, whole.result.half_width,
    ):  # fmt: skip
        lines.append(f"| {name} | {unit} | {e1:.4g} +/- {h1:.2g} | {e2:.4g} +/- {h2:.2g} |")
    lines += [
        "",
        f"Times: the selection on the whole log {fit_whole_s:.0f} s; a fit of the selected keys on {args.split:g} s of log "
        f"{first['selected keys'][1]:.1f} s ({part.evaluations} closed-loop runs).",
        "",
        "Open-loop prediction of the angles from the logged voltages, windows from the log's state, the twin fitted "
        f"on 0-{args.split:g} s, held-out windows (RMS deg, roll / pitch / yaw):",
        "",
    ]
    for pr in held.predictions:
        lines.append(f"- {pr.horizon_s:g} s: " + " / ".join(f"{v:.3f}" for v in pr.held_out_rms_deg) + f" ({pr.held_out_windows} windows)")
    lines += ["", "![rig against the twin fitted on the first part](rig.png)", ""]
    text = "\n".join(lines)
    args.out.mkdir(parents=True, exist_ok=True)
    write_text(args.out / "rig.md", text, "rig.md")
    write_figure(held, args.out / "rig.png", "rig.png")
    write_text(HERE / "rig" / "fitted.toml", fitted_toml(whole), "fitted.toml")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
