"""A background thread that calls a ``poll()`` until it is stopped: the real-time mode of both
ends of the link, which are otherwise driven by their caller's own clock."""

from __future__ import annotations

import threading
from typing import Callable

__all__ = ["Poller"]


class Poller:
    """Runs ``poll`` every ``interval_s`` seconds in a daemon thread named ``name``."""

    def __init__(self, poll: Callable[[], object], name: str) -> None:
        self._poll = poll
        self._name = name
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def running(self) -> bool:
        """Whether the thread runs."""
        return self._thread is not None

    def start(self, interval_s: float) -> None:
        """Starts the thread; does nothing if it runs already."""
        if self._thread is not None:
            return
        self._stop.clear()

        def run() -> None:
            while not self._stop.is_set():
                self._poll()
                self._stop.wait(interval_s)

        self._thread = threading.Thread(target=run, name=self._name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stops the thread and waits for it; safe to call when it does not run."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
