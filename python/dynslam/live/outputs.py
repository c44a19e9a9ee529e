"""What a live run writes on the side: the status line, the recording of its scans and the
map at the end."""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from pathlib import Path
from typing import Any, Callable, TextIO

import numpy as np

from dynslam.errors import DynslamError

__all__ = ["Recorder", "StatusLine", "write_map"]

log = logging.getLogger("dynslam.live")


class StatusLine:
    def __init__(self, stream: TextIO | None, interval: float) -> None:
        self.stream = stream
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self.interval = 0.5 if self.tty else interval
        self.next = time.monotonic() + (0.5 if self.tty else interval)
        self.width = 0

    def maybe(self, text: Callable[[], str]) -> None:
        if self.stream is None:
            return
        now = time.monotonic()
        if now < self.next:
            return
        self.next = now + self.interval
        line = text()
        try:
            if self.tty:
                pad = max(0, self.width - len(line))
                self.stream.write("\r" + line + " " * pad)
                self.width = len(line)
            else:
                self.stream.write(line + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            self.stream = None

    def end(self) -> None:
        if self.stream is not None and self.tty and self.width:
            try:
                self.stream.write("\n")
                self.stream.flush()
            except (OSError, ValueError):
                pass


class Recorder:
    """Streams scans to a CARMEN log from a thread of its own, so that a slow disk never holds
    up the loop. A scan the format cannot hold (beams not evenly spaced) is left out and
    counted; a write error (a full disk) ends the recording and keeps what it has. Either is
    logged and kept in :attr:`error`; the loop goes on."""

    _END = object()

    def __init__(self, path: str | Path) -> None:
        import queue

        self.path = Path(path)
        self.written = 0
        self.left_out = 0
        self.error: str | None = None
        self._stopped = False
        self._queue: queue.Queue[Any] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="live-record", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from dynslam.io.datasets.carmen import RobotLaser1Writer

        try:
            out = RobotLaser1Writer(self.path, hostname="dynslam-live")
        except OSError as e:
            self._stop(f"{self.path}: {e}")
            return
        try:
            while (scan := self._queue.get()) is not self._END:
                try:
                    out.write(scan)
                except DynslamError as e:
                    self.left_out += 1
                    if self.error is None:
                        self.error = str(e)
                        log.error("scan not recorded: %s", e)
                self.written = out.written
        except Exception as e:  # noqa: BLE001 - a recording must never end the run
            self._stop(f"{self.path}: {e}")
        finally:
            try:
                out.close()
            except OSError as e:
                log.error("recording %s not finished: %s (what was written is in %s)", self.path, e, out.partial)

    def _stop(self, why: str) -> None:
        self.error = why
        self._stopped = True
        log.error("recording stopped: %s", why)

    def add(self, scan: Any, pose: np.ndarray) -> None:
        if not self._stopped:
            self._queue.put(dataclasses.replace(scan, pose=np.array(pose, dtype=np.float64)))

    def close(self) -> None:
        self._queue.put(self._END)
        self._thread.join()


def write_map(prefix: Path, grid: Any) -> list[str]:
    """The loop's map in every format (:func:`dynslam.io.mapfiles.write_map_files`); an error is
    logged, not raised (the robot is stopped already and the summary must still come)."""
    from dynslam.io.mapfiles import write_map_files

    try:
        return [str(f) for f in write_map_files(prefix, grid)]
    except (OSError, DynslamError) as e:
        log.error("map not written to %s: %s", prefix, e)
        return []
