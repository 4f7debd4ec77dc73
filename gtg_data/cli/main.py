"""Entry point of the `gtg-data` console script: discovers the verb modules of gtg_data.cli.

Only the verb being run is imported (its module imports what it needs when it runs), so a verb's start-up
does not pay for every other verb's dependencies; `gtg-data --help` and unknown verbs load them all.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
import time

# start of the current command: the CLI's import for the first main() of a process, else that main() call
# (predict --timings reports start-up, imports + parser, from here)
START = time.perf_counter()
_CALLS = 0

import gtg_data  # noqa: E402
import gtg_data.cli as cli_pkg  # noqa: E402
from gtg_data.errors import GtgDataError  # noqa: E402


def verb_names() -> list[str]:
    """The verb modules of gtg_data.cli, sorted."""
    return sorted(m.name for m in pkgutil.iter_modules(cli_pkg.__path__)
                  if m.name != "main" and not m.name.startswith("_"))


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The gtg-data parser with every verb, or with the verb whose module is `only` alone."""
    parser = argparse.ArgumentParser(
        prog="gtg-data",
        description="GraspNet-1Billion scenes to relabelled GtG 2.0 graph datasets; training, inference, evaluation.",
    )
    parser.add_argument("--version", action="version", version=f"gtg-data {gtg_data.__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging of gtg-data's own loggers")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in verb_names():
        if only is not None and name != only:
            continue
        importlib.import_module(f"gtg_data.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    global START, _CALLS
    if _CALLS:
        START = time.perf_counter()
    _CALLS += 1
    argv = sys.argv[1:] if argv is None else list(argv)
    verb = next((a.replace("-", "_") for a in argv if not a.startswith("-")), None)  # module of the verb
    parser = build_parser(verb if verb in verb_names() else None)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    # -v: DEBUG for gtg_data.* only; third-party DEBUG (matplotlib's font manager, fsspec, ...) stays off
    logging.getLogger("gtg_data").setLevel(logging.DEBUG if args.verbose else logging.NOTSET)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:  # first: an error of the tree that is also a ValueError (WhereError) is an argument
        print(f"gtg-data {args.command}: invalid argument: {exc}", file=sys.stderr)
        return 2
    except GtgDataError as exc:
        print(f"gtg-data {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
