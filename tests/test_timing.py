"""StageTimer: stages add up, and wall time no stage covers is shown, not hidden."""

from __future__ import annotations

from gtg_data.timing import NULL_TIMER, StageTimer


def rows(table: str) -> dict[str, float]:
    """{stage: seconds} of a table (the header skipped; "total" has no share column)."""
    out = {}
    for line in table.splitlines()[1:]:
        parts = line.split()
        n = 2 if line.endswith("%") else 1
        out[" ".join(parts[:-n])] = float(parts[-n])
    return out


def test_table_shows_the_time_outside_the_stages():
    t = StageTimer()
    t.add("imports", 1.5)
    t.add("scoring", 2.0)
    t.add("imports", 0.5)  # a stage used twice accumulates
    r = rows(t.table(total=10.0))
    assert r == {"imports": 2.0, "scoring": 2.0, "(outside the stages)": 6.0, "total": 10.0}
    assert "(outside the stages)" not in t.table()  # no total given: the stages are the total
    assert rows(t.table())["total"] == 4.0


def test_null_timer_records_nothing():
    with NULL_TIMER.stage("x"):
        pass
    NULL_TIMER.add("y", 1.0)
    assert NULL_TIMER.seconds == {}
