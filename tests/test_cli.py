"""Every `gtg-data` verb is discoverable and answers --help (the CLI contract of gtg_data.cli)."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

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


def _verb_parser(verb):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices[verb]


@pytest.mark.parametrize("verb", _verbs())
def test_every_verb_has_help(verb, capsys):
    """`gtg-data VERB --help` exits 0 and names the verb, says what it does and lists each option with a text."""
    with pytest.raises(SystemExit) as exc:
        main([verb, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: gtg-data {verb}")
    p = _verb_parser(verb)
    assert p.description and " ".join(p.description.split())[:40] in " ".join(out.split())
    for action in p._actions:
        if action.help == argparse.SUPPRESS or not action.option_strings:
            continue
        assert action.help, (verb, action.option_strings, "an option without a help text")
        assert any(o in out for o in action.option_strings), (verb, action.option_strings)


def _documented_flags():
    """(file, verb, flag) for every `gtg-data VERB ... --flag` written in README.md and docs/*.md."""
    repo = Path(__file__).resolve().parents[1]
    verbs = set(_verbs())
    found = set()
    for doc in [repo / "README.md", *sorted((repo / "docs").glob("*.md"))]:
        for line in doc.read_text().splitlines():
            for m in re.finditer(r"gtg-data ([a-z][a-z-]*)([^`\n|;]*)", line):
                if m.group(1) not in verbs:
                    continue
                rest = re.split(r"gtg-data |\bmake |&&", m.group(2))[0]
                found |= {(doc.name, m.group(1), f) for f in re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", rest)}
    return sorted(found)


def test_documented_flags_exist():
    """Every flag the README and docs/ show on a verb's command line is an option of that verb."""
    flags = _documented_flags()
    assert len(flags) > 100  # the docs show most verbs with their flags
    missing = [(doc, verb, flag) for doc, verb, flag in flags
               if flag not in {o for a in _verb_parser(verb)._actions for o in a.option_strings}]
    assert not missing, missing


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
