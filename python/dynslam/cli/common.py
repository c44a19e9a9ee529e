"""What every command group of the command line shares: the exit statuses, the usage error and
the way a command is added."""

from __future__ import annotations

import argparse
from typing import Any

from dynslam.errors import DynslamError

__all__ = ["EXIT_STATUS", "Commands", "HelpFormatter", "UsageError"]

#: The exit statuses of every command, as ``--help`` lists them.
EXIT_STATUS = """\
exit status:
  0    done
  1    done, but the result is below its own bar (eval-slam: no relation matched;
       navigate: the goal was not reached; batch: a task failed, its row says why;
       tune: no trial was feasible, no detector config written)
  2    usage error (a wrong option or value: "dynslam: usage error: ...") or data error
       (a file that cannot be read or written, a malformed log: "dynslam: error: ...")
  130  interrupted (Ctrl-C)
A closed standard output (dynslam ... | head) ends the command quietly with status 0."""


class UsageError(DynslamError):
    """A wrong option or option value (exit status 2, reported as a usage error)."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help that shows every option's default (as ``ArgumentDefaultsHelpFormatter`` does), except
    where the help names it already, and not for flags and options without one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or "default" in text.lower()
            or default is None
            or default is False
            or default == argparse.SUPPRESS
            or not (action.option_strings or action.nargs in ("?", "*"))
        ):
            return text
        return text + " (default: %(default)s)"


class Commands:
    """``add_parser`` with the help formatter and the exit statuses on every command."""

    def __init__(self, commands: Any) -> None:
        self._commands = commands

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        kwargs.setdefault("description", kwargs.get("help"))
        parser: argparse.ArgumentParser = self._commands.add_parser(
            name, epilog=EXIT_STATUS, formatter_class=HelpFormatter, **kwargs
        )
        return parser
