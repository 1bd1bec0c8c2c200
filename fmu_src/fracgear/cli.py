"""Command-line interface `fracgear`."""
import argparse

from . import __version__


def main(argv=None):
    parser = argparse.ArgumentParser(prog="fracgear", description=__doc__)
    parser.add_argument("--version", action="version", version=f"fracgear {__version__}")
    parser.parse_args(argv)
    parser.print_help()
    return 0
