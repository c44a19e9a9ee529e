"""What every command group of the command line shares: the exit statuses, the usage error,
the way a command is added and the progress bar of a log."""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Iterator
from typing import Any

from dynslam.errors import DynslamError

__all__ = ["EXIT_STATUS", "Commands", "HelpFormatter", "UsageError", "log_progress"]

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


def log_progress(scans: Iterable[Any], dataset: Any, desc: str, quiet: bool) -> Iterator[Any]:
    """``scans`` (read from ``dataset``) with a progress bar in bytes of the log on disk, so that
    it has a total and an ETA before the scans are counted; the scans read so far are shown
    beside it."""
    from tqdm import tqdm

    bar = tqdm(total=dataset.size_bytes, desc=desc, unit="B", unit_scale=True, unit_divisor=1024, disable=quiet or None)
    try:
        for count, scan in enumerate(scans, start=1):
            bar.update(max(dataset.bytes_read - bar.n, 0))
            bar.set_postfix_str(f"{count} scans", refresh=False)
            yield scan
        bar.update(max(bar.total - bar.n, 0))
    finally:
        bar.close()
