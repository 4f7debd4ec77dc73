"""Every `gtg-data` verb is discoverable and answers --help (the CLI contract of gtg_data.cli)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gtg_data.cli.main import build_parser, main


def _verbs() -> list[str]:
    parser = build_parser()
    for action in parser._actions:
        if action.__class__.__name__ == "_SubParsersAction":
            return sorted(action.choices)
    return []


def test_top_level_help_lists_verbs(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for verb in _verbs():
        assert verb in out


@pytest.mark.parametrize("verb", _verbs())
def test_every_verb_has_help(verb, capsys):
    with pytest.raises(SystemExit) as exc:
        main([verb, "--help"])
    assert exc.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_console_script_runs():
    proc = subprocess.run([sys.executable, "-m", "gtg_data.cli.main", "--version"], capture_output=True, text=True)
    assert proc.returncode == 0
    assert "gtg-data" in proc.stdout


def test_verbose_turns_on_debug_for_gtg_data_loggers_only(tmp_path, capsys):
    import logging

    gtg, mpl, root = logging.getLogger("gtg_data"), logging.getLogger("matplotlib.font_manager"), logging.getLogger()
    saved = root.handlers[:], root.level
    root.handlers = []  # as in a fresh process, so that main's basicConfig takes effect
    try:
        assert main(["-v", "info", str(tmp_path / "no-store")]) == 2  # any verb; it fails fast
        assert gtg.isEnabledFor(logging.DEBUG) and logging.getLogger("gtg_data.pipeline.runner").isEnabledFor(logging.DEBUG)
        assert not mpl.isEnabledFor(logging.DEBUG)
        assert main(["info", str(tmp_path / "no-store")]) == 2
        assert not logging.getLogger("gtg_data.pipeline.runner").isEnabledFor(logging.DEBUG)
    finally:
        gtg.setLevel(logging.NOTSET)
        for h in root.handlers:
            root.removeHandler(h)
        root.handlers = saved[0]
        root.setLevel(saved[1])
