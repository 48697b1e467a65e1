"""``slosh``: the one console command of the system.

Subcommands are registered by the packages that own them; the solver's never import
zenoh, mcap or rerun.
"""

from __future__ import annotations

import argparse
import sys

from solver import __version__
from solver.cli import add_commands as add_solver_commands


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="slosh", description="Long-time SPH sloshing simulation as a service")
    p.add_argument("--version", action="version", version=f"slosh {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    add_solver_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
