"""``hover-twin check-gains``: the gain condition (43) and Assumption 2, analysed and tried on the plant."""

from __future__ import annotations

import argparse

from ..signals import terminate_as_interrupt
from .common import EXIT_OK, add_config, positive_float, whole_number
from .sweep import load_config_and_doc


def register(subparsers) -> None:
    cg = subparsers.add_parser("check-gains", help="the gain condition (43) and Assumption 2, analysed and tried on the plant")
    add_config(cg, "configuration file (gains, estimates, plant)")
    cg.add_argument("--no-sweep", action="store_true", help="the analysis only, without the B scale sweep")
    cg.add_argument("--ics", choices=("diagonal", "grid"), default="diagonal", help="family for the B scale sweep (default diagonal)")
    cg.add_argument("--duration", type=positive_float, metavar="S", help="simulated time per run of the B scale sweep, s")
    cg.add_argument("--workers", type=whole_number(0), default=0, metavar="N", help="threads of the compiled batched core (default 0: one per core)")
    cg.set_defaults(func=cmd_check_gains)


def cmd_check_gains(args: argparse.Namespace) -> int:
    from ..controllers.paper_gains import analyse, format_analysis, format_scale_sweep
    from ..sweep.scale import scale_sweep

    config, _ = load_config_and_doc(args)
    print(format_analysis(analyse(config)))
    if args.no_sweep:
        return EXIT_OK
    print()
    from ..sweep import CONVERGED_DEG, TAIL_FRACTION

    family = "every combination of 5..25 deg" if args.ics == "grid" else "roll = pitch = yaw = 5..25 deg"
    print(
        f"empirical: the paper's family ({family}, pitch and roll) with the true B (b and d) scaled; a factor passes when "
        f"every run completes with its error angle below {CONVERGED_DEG:g} deg over the last {100 * TAIL_FRACTION:g} % of the run"
    )
    with terminate_as_interrupt():
        result = scale_sweep(config, ics=args.ics, workers=args.workers)
    print(format_scale_sweep(result, config))
    return EXIT_OK
