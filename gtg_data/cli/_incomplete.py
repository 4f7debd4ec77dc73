"""The exit status and stderr warning shared by the verbs that read a possibly damaged MCAP session
(replay, export-scene): what was intact is used, the rest is named, and the exit status says so."""

from __future__ import annotations

import sys

EXIT_INCOMPLETE = 3  # documented exit status of a verb that read an incomplete (truncated or damaged) session


def warn_incomplete(log, verb: str, done: str) -> int:
    """0 for a complete session; else the warning on stderr (`done` says what was made of the intact
    part, then every lost range / stop note of the log) and EXIT_INCOMPLETE."""
    if log.complete:
        return 0
    print(f"gtg-data {verb}: warning: session {log.path} is incomplete "
          f"({'damaged' if log.lost else 'truncated'}); {done}:", file=sys.stderr)
    for n in log.notes:
        print(f"  {n}", file=sys.stderr)
    return EXIT_INCOMPLETE
