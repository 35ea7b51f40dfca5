"""Command-line interface: ``dgmp <command> ...`` (see ``dgmp --help``).

Exit status: 0 success; 1 the method ran but found no plan or the plan failed;
2 bad input (the message on stderr names the file, the field and what was
expected). Nothing is written to ``--out`` unless the command succeeded.
"""

from __future__ import annotations

import argparse
import sys

from dgmp import __version__


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser with one sub-command per pipeline step."""
    parser = argparse.ArgumentParser(prog="dgmp", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"dgmp {__version__}")
    parser.add_subparsers(dest="command", metavar="COMMAND")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    return 0
