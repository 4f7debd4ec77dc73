"""`gtg-data replay`: re-run candidates and scoring on a logged session and compare the choices."""

from __future__ import annotations

from gtg_data.cli._incomplete import EXIT_INCOMPLETE, warn_incomplete


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "replay", help="replay an MCAP cell session: re-score every capture and compare with the logged choices",
        description="Reads SESSION.mcap with a streaming reader (a truncated file replays its intact part), "
                    "re-runs cloud processing, 4-DoF candidate generation and scoring on every logged capture "
                    "(with the logged scorer, or --ensemble DIR), and reports per attempt the logged choice "
                    "against the new one (same grasp within 5 mm / 1 deg, score change), then the logged "
                    "outcomes as table:robotics_experiments. A damaged session is read past its damaged chunks "
                    "(through the summary's chunk index, or by scanning for the next intact chunk); the lost chunks "
                    f"and time ranges are reported on stderr. Exit status: 0 complete, {EXIT_INCOMPLETE} the "
                    "session is incomplete (truncated or damaged: what was intact was replayed, and the outcome "
                    "table is marked partial), 2 error (e.g. not an MCAP file).")
    p.add_argument("session", help="session .mcap written by `gtg-data cell`")
    p.add_argument("--ensemble", default=None, help="score with this ensemble folder instead of the logged scorer")
    p.add_argument("--summary-only", action="store_true", help="only read the log and print the outcome table")
    p.set_defaults(func=run)


def _warn_incomplete(log) -> int:
    return warn_incomplete(log, "replay", "replayed what was intact")


def run(args) -> int:
    from gtg_data.cell.replay import format_replay, replay_session, summarise_outcomes
    from gtg_data.cell.session import format_table
    from gtg_data.sessions import read_session

    if args.summary_only:
        log = read_session(args.session)
        print(format_table(summarise_outcomes(log), partial=not log.complete))
        if log.complete:
            for n in log.notes:
                print(f"note: {n}")
        return _warn_incomplete(log)
    report = replay_session(args.session, args.ensemble)
    print(format_replay(report))
    return _warn_incomplete(report.log)
