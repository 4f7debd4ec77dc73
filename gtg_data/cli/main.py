"""Entry point of the `gtg-data` console script: discovers the verb modules of gtg_data.cli."""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys

import gtg_data
import gtg_data.cli as cli_pkg
from gtg_data.errors import GtgDataError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gtg-data",
        description="GraspNet-1Billion scenes to relabelled GtG 2.0 graph datasets; training, inference, evaluation.",
    )
    parser.add_argument("--version", action="version", version=f"gtg-data {gtg_data.__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging of gtg-data's own loggers")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in sorted(pkgutil.iter_modules(cli_pkg.__path__), key=lambda m: m.name):
        if mod.name == "main" or mod.name.startswith("_"):
            continue
        module = importlib.import_module(f"gtg_data.cli.{mod.name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    # -v: DEBUG for gtg_data.* only; third-party DEBUG (matplotlib's font manager, fsspec, ...) stays off
    logging.getLogger("gtg_data").setLevel(logging.DEBUG if args.verbose else logging.NOTSET)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except GtgDataError as exc:
        print(f"gtg-data {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"gtg-data {args.command}: invalid argument: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
