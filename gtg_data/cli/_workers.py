"""The --workers / --scheduler (/ --no-dask) flags of the verbs that work unit by unit, all handed to
gtg_data.fanout.run_units, the one place they are honoured; and each verb's failure policy in its --help."""

from __future__ import annotations

SCHEDULER_HELP = ("where the units run: 'inline' (this process, one after another), 'threads' (threads of this "
                  "process), or the address of a dask scheduler, e.g. tcp://HOST:8786 (default: "
                  "$DASK_SCHEDULER_ADDRESS, else a dask LocalCluster of --workers processes)")

POLICIES = {
    "record": "failures: a unit that fails (after its retries; a worker crash included) is recorded with its "
              "error and the other units go on; the exit status is 1 when any unit failed.",
    "raise": "failures: the first unit that fails stops the run with its error; the units not "
             "finished are cancelled and no partial result is written.",
}


def add_fanout_flags(p, *, policy: str, workers_default: int | None = 0,
                     workers_help: str = "LocalCluster worker processes (0 = CPU cores)", no_dask: bool = False,
                     scheduler_help: str = SCHEDULER_HELP):
    """Add --workers and --scheduler (and --no-dask, the older spelling of --scheduler inline) to parser `p`,
    and state the verb's failure policy ("record" or "raise") at the end of its --help."""
    p.add_argument("--workers", type=int, default=workers_default, help=workers_help)
    p.add_argument("--scheduler", help=scheduler_help)
    if no_dask:
        p.add_argument("--no-dask", action="store_true", help="run the units one after another in this process "
                                                              "(the same as --scheduler inline)")
    p.epilog = " ".join(x for x in (p.epilog, POLICIES[policy]) if x)


def scheduler_of(args) -> str | None:
    """The --scheduler value run_units is given ("inline" for --no-dask); checks --workers >= 0."""
    if args.workers is not None and args.workers < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    return "inline" if getattr(args, "no_dask", False) else args.scheduler
