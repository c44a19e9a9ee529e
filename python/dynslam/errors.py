"""The exceptions dynslam raises. All derive from :class:`DynslamError` (a ``ValueError``)."""

from __future__ import annotations

from dynslam._core import DynslamError

__all__ = ["DynslamError", "LogFormatError"]


class LogFormatError(DynslamError):
    """A log, recording or detections file that cannot be read.

    The message starts with ``path:line:`` (or ``path:`` with a field or offset) so an editor
    can jump to the place.
    """

    def __init__(self, path: object, line: int | None, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")

    def __reduce__(self) -> tuple[type[LogFormatError], tuple[str, int | None, str]]:
        # Pickled by its own arguments, so that an error raised in a worker process arrives whole.
        return (type(self), (self.path, self.line, self.message))
