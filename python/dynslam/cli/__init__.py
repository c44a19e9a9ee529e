"""The ``dynslam`` command line: :func:`main`, with one module per command group (:mod:`~dynslam.cli.logs`,
:mod:`~dynslam.cli.eval`, :mod:`~dynslam.cli.runs`, :mod:`~dynslam.cli.robot`)."""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence
from typing import Any, TextIO

from dynslam.cli.common import EXIT_STATUS, Commands, HelpFormatter, UsageError
from dynslam.errors import DynslamError

__all__ = ["EXIT_STATUS", "UsageError", "main"]


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors say they are usage errors."""

    def error(self, message: str) -> Any:  # argparse declares NoReturn
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: usage error: {message}\n(see '{self.prog} --help')\n")


class _Stdout:
    """``sys.stdout`` as a command sees it: notes when the reader of a pipe went away, so that
    ``dynslam ... | head`` ends quietly while a broken socket stays an error."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.broken = False

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self.broken = True
            raise

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self.broken = True
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _parser() -> argparse.ArgumentParser:
    from dynslam._core import __version__
    from dynslam.cli import eval as scoring
    from dynslam.cli import logs, robot, runs

    parser = _Parser(
        prog="dynslam",
        description="Mapping among moving people: 2D lidar SLAM, dynamic-object detection, planning.",
        epilog=EXIT_STATUS,
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"dynslam {__version__}")
    sub = Commands(parser.add_subparsers(dest="command", required=True, metavar="COMMAND"))
    # The order of --help's list: logs, scoring, simulated runs, the robot.
    for group in (logs, scoring, runs, robot):
        group.add_commands(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (a log's stamps out of order, ...) as one ``dynslam: warning:`` line."""
    print(f"dynslam: warning: {message}", file=sys.stderr)


def _report(kind: str, message: str) -> None:
    # The bag reader names its Python argument; on the command line it is --topic.
    message = message.replace("choose one with topic=", "choose one with --topic")
    print(f"dynslam: {kind}: {message}", file=sys.stderr)


def _quiet_stdout() -> None:
    """After the reader of standard output went away: send what is still buffered to
    /dev/null, so that the interpreter's last flush does not report the broken pipe."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass  # not a real file (a test's capture): nothing is flushed at exit


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the command line; returns the exit status (:data:`EXIT_STATUS`)."""
    parser = _parser()
    stdout = _Stdout(sys.stdout)
    saved = sys.stdout
    sys.stdout = stdout  # type: ignore[assignment]
    command = "COMMAND"
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _show_warning
        try:
            args = parser.parse_args(argv)  # --help and --version write to stdout too
            command = args.command
            status = int(args.func(args))
            stdout.flush()
            return status
        except BrokenPipeError as e:
            if stdout.broken:
                sys.stdout = saved
                _quiet_stdout()
                return 0
            _report("error", f"{e.filename + ': ' if e.filename else ''}{e.strerror or e}")
            return 2
        except UsageError as e:
            _report("usage error", f"{e} (see 'dynslam {command} --help')")
            return 2
        except DynslamError as e:
            _report("error", str(e))
            return 2
        except OSError as e:
            where = f"{e.filename}: " if e.filename else ""
            _report("error", f"{where}{e.strerror or e}")
            return 2
        except KeyboardInterrupt:
            print("dynslam: interrupted", file=sys.stderr)
            return 130
        finally:
            if sys.stdout is stdout:
                sys.stdout = saved
