"""The help formatter of the verbs that list their defaults: "(default: X)" only where it tells something."""

from __future__ import annotations

import argparse
import re

_SAYS_DEFAULT = re.compile(r"\bdefault\b", re.IGNORECASE)


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's ArgumentDefaultsHelpFormatter without its noise: no "(default: None)" (an option with no
    value, or a required one), no "(default: False)" of a flag, and nothing added to a help text that already
    states its default."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (action.required or action.default in (None, False, argparse.SUPPRESS)
                or isinstance(action, argparse._HelpAction) or _SAYS_DEFAULT.search(text)):
            return text
        return super()._get_help_string(action)
