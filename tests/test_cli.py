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
