"""Command-line interface `fracgear`: two-stage gear train with fractional Kelvin–Voigt tooth coupling."""
import argparse
import json
import sys

from . import __version__


# ------------------------------------------------------------------------------------------
# gear-train parameters as options (generated from train.PARAMETERS, same names as the library)
# ------------------------------------------------------------------------------------------
def add_train_options(parser):
    """Add one option per GearTrain parameter (`--J_1`, `--c_alpha_1`, …; dashes also accepted)."""
    from .train import PARAMETERS

    group = parser.add_argument_group("gear-train parameters (defaults: Table 1 of the seed paper)")
    for p in PARAMETERS:
        flags = [f"--{p.name}"]
        if "_" in p.name:
            flags.append(f"--{p.name.replace('_', '-')}")
        group.add_argument(*flags, dest=p.name, metavar="X", type=str, default=None,
                           help=f"{p.description} [{p.unit}], default {p.default:g}, range {p.range_text()}")
    return group


def train_from_args(parser, args):
    """GearTrain from the parsed options; invalid values end the program with the library's message."""
    from .train import PARAMETERS, GearTrain

    values = {p.name: getattr(args, p.name) for p in PARAMETERS if getattr(args, p.name) is not None}
    try:
        return GearTrain.from_dict(values)
    except ValueError as exc:
        parser.error(str(exc))


# ------------------------------------------------------------------------------------------
# subcommands
# ------------------------------------------------------------------------------------------
def _cmd_modes(parser, args):
    from .paper import format_modal_table, modal_table

    table = modal_table(train_from_args(parser, args))
    if args.json:
        json.dump(table, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_modal_table(table))
    return 0


def _cmd_figures(parser, args):
    import matplotlib

    matplotlib.use("Agg")
    from .paper import make_figures

    train = train_from_args(parser, args)
    try:
        paths = make_figures(args.out, train, quick=args.quick, points=args.points, dpi=args.dpi,
                             scaling=args.scaling, progress=not args.no_progress, only=args.only)
    except ValueError as exc:
        parser.error(str(exc))
    for p in paths:
        print(p)
    return 0


def build_parser():
    parser = argparse.ArgumentParser(prog="fracgear", description=__doc__)
    parser.add_argument("--version", action="version", version=f"fracgear {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("modes", help="natural frequencies, mode shapes and modal coefficients of the train",
                       description="Linear modes of the train (rigid mode first): frequencies in Hz, mode shapes "
                                   "normalised to the pinion, u_s = ω_s²/ω0², ω_s, ω_αs, strain-energy share per "
                                   "mesh, and whether the fractional coupling is proportional (modes decouple).")
    p.add_argument("--json", action="store_true", help="print a JSON object instead of a table")
    add_train_options(p)
    p.set_defaults(func=_cmd_modes, subparser=p)

    p = sub.add_parser("figures", help="write PNG figures reproducing Figures 2–7 of the seed paper",
                       description="Write PNG figures reproducing Figures 2–7 of the seed paper (eigen amplitudes, "
                                   "fractional time components η_s, ζ_s and modes ξ_s, surfaces ξ_s(α, t)) from the "
                                   "corrected model. See docs/model.md for conventions and initial conditions.")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.add_argument("--quick", action="store_true", help="coarse grids (fast; for tests and previews)")
    p.add_argument("--points", type=int, default=None, metavar="N",
                   help="time points per curve (default 600, 150 with --quick)")
    p.add_argument("--dpi", type=int, default=110, help="resolution of the PNGs (default 110)")
    p.add_argument("--scaling", choices=("matched", "fixed"), default="matched",
                   help="how cα varies with α across the curves: 'matched' keeps κω_1^α = cα ω_1^α/c of the given "
                        "train (same dimensionless coefficient for every α, default); 'fixed' keeps cα itself")
    p.add_argument("--only", nargs="+", metavar="FIG", default=None,
                   help="write only these figures (e.g. 2 4 7 caputo)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_train_options(p)
    p.set_defaults(func=_cmd_figures, subparser=p)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    try:
        return args.func(args.subparser, args)
    except BrokenPipeError:   # output piped into `head` & co.: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
