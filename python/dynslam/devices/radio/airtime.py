"""LoRa airtime and a duty-cycle budget the link charges every transmission to.

The airtime formula is Semtech's (SX127x/SX126x data sheets, "LoRa modem: time on air"):

    T_sym      = 2**SF / BW
    T_preamble = (n_preamble + 4.25) * T_sym
    n_payload  = 8 + max(ceil((8*PL - 4*SF + 28 + 16*CRC - 20*IH) / (4*(SF - 2*DE))) * CR, 0)
    T          = T_preamble + n_payload * T_sym

with PL the payload in bytes, CRC = 1 when the radio's CRC is on, IH = 1 for an implicit header,
DE = 1 when low-data-rate optimisation is on (automatic: when a symbol lasts more than 16 ms, i.e.
SF11 and SF12 at 125 kHz) and CR the coding-rate denominator (5 for 4/5 ... 8 for 4/8).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable

from dynslam.errors import DynslamError

__all__ = ["DutyCycleBudget", "DutyCycleExceeded", "lora_airtime_s", "uart_time_s"]


class DutyCycleExceeded(DynslamError):
    """A transmission would take the link over its duty-cycle budget."""

    def __init__(self, message: str, *, airtime_s: float, used_s: float, allowed_s: float,
                 retry_after_s: float) -> None:
        self.airtime_s = airtime_s
        self.used_s = used_s
        self.allowed_s = allowed_s
        #: Seconds until the transmission would fit (``math.inf`` if it never can).
        self.retry_after_s = retry_after_s
        super().__init__(message)


def lora_airtime_s(payload_bytes: int, sf: int = 7, bw_hz: float = 125_000.0, cr: int = 5,
                   preamble: int = 8, *, crc: bool = True, explicit_header: bool = True,
                   low_data_rate_optimize: bool | None = None) -> float:
    """Time on air, in seconds, of one LoRa packet of ``payload_bytes`` bytes.

    ``cr`` is the coding-rate denominator: 5 for 4/5 (the default) up to 8 for 4/8.
    ``low_data_rate_optimize=None`` switches it on when a symbol lasts more than 16 ms, as the
    modems do.
    """
    if not 0 <= payload_bytes <= 255:
        raise ValueError(f"payload_bytes must be 0..255, not {payload_bytes}")
    if not 6 <= sf <= 12:
        raise ValueError(f"sf must be 6..12, not {sf}")
    if not 5 <= cr <= 8:
        raise ValueError(f"cr is the coding-rate denominator 5..8 (4/5..4/8), not {cr}")
    if bw_hz <= 0:
        raise ValueError(f"bw_hz must be positive, not {bw_hz}")
    t_sym = (2**sf) / bw_hz
    de = (t_sym > 0.016) if low_data_rate_optimize is None else bool(low_data_rate_optimize)
    t_preamble = (preamble + 4.25) * t_sym
    numerator = 8 * payload_bytes - 4 * sf + 28 + 16 * int(crc) - 20 * int(not explicit_header)
    n_payload = 8 + max(math.ceil(numerator / (4 * (sf - 2 * int(de)))) * cr, 0)
    return t_preamble + n_payload * t_sym


def uart_time_s(n_bytes: int, baudrate: int = 9600, bits_per_byte: int = 10) -> float:
    """Time to move ``n_bytes`` over a UART (8N1: 10 bits a byte)."""
    return n_bytes * bits_per_byte / baudrate


class DutyCycleBudget:
    """A sliding-window airtime budget: at most ``fraction * window_s`` seconds on air in any
    window of ``window_s`` seconds (EU868: 1 % or 10 % of an hour, depending on the sub-band).

    :meth:`charge` records a transmission or raises :class:`DutyCycleExceeded` (recording
    nothing) when it would not fit in the window that ends when it ends. Thread-safe.
    """

    def __init__(self, fraction: float = 0.10, window_s: float = 3600.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"fraction must be in (0, 1], not {fraction}")
        if window_s <= 0:
            raise ValueError(f"window_s must be positive, not {window_s}")
        self.fraction = float(fraction)
        self.window_s = float(window_s)
        self.clock = clock
        self._events: deque[tuple[float, float]] = deque()  # (start, airtime)
        self._lock = threading.Lock()
        #: Airtime charged since creation, seconds.
        self.total_s = 0.0
        #: Transmissions refused.
        self.refusals = 0

    @property
    def allowed_s(self) -> float:
        """Airtime allowed in one window, seconds."""
        return self.fraction * self.window_s

    def _used_between(self, lo: float, hi: float) -> float:
        used = 0.0
        for start, air in self._events:
            overlap = min(hi, start + air) - max(lo, start)
            if overlap > 0:
                used += overlap
        return used

    def _prune(self, now: float) -> None:
        horizon = now - self.window_s
        while self._events and self._events[0][0] + self._events[0][1] <= horizon:
            self._events.popleft()

    def used_s(self, now: float | None = None) -> float:
        """Airtime spent in the window ending at ``now``."""
        now = self.clock() if now is None else now
        with self._lock:
            self._prune(now)
            return self._used_between(now - self.window_s, now)

    def fraction_used(self, now: float | None = None) -> float:
        """Share of the window spent on air (compare with :attr:`fraction`)."""
        return self.used_s(now) / self.window_s

    def can_send(self, airtime_s: float, now: float | None = None) -> bool:
        now = self.clock() if now is None else now
        with self._lock:
            self._prune(now)
            end = now + airtime_s
            return self._used_between(end - self.window_s, end) + airtime_s <= self.allowed_s + 1e-12

    def retry_after_s(self, airtime_s: float, now: float | None = None) -> float:
        """Seconds from ``now`` until a transmission of ``airtime_s`` would fit."""
        now = self.clock() if now is None else now
        if airtime_s > self.allowed_s:
            return math.inf
        if self.can_send(airtime_s, now):
            return 0.0
        with self._lock:
            # The budget frees up as old transmissions leave the window: try each end point.
            candidates = sorted(s + a + self.window_s - airtime_s - now for s, a in self._events)
            events = list(self._events)
        for wait in candidates:
            if wait <= 0:
                continue
            end = now + wait + airtime_s
            used = 0.0
            for start, air in events:
                overlap = min(end, start + air) - max(end - self.window_s, start)
                if overlap > 0:
                    used += overlap
            if used + airtime_s <= self.allowed_s + 1e-9:
                return wait
        return self.window_s

    def charge(self, airtime_s: float, now: float | None = None) -> None:
        """Record a transmission of ``airtime_s`` starting at ``now``; raise
        :class:`DutyCycleExceeded` instead if it would exceed the budget."""
        now = self.clock() if now is None else now
        with self._lock:
            self._prune(now)
            end = now + airtime_s
            used = self._used_between(end - self.window_s, end)
            if used + airtime_s > self.allowed_s + 1e-12:
                self.refusals += 1
                refused = True
            else:
                self._events.append((now, airtime_s))
                self.total_s += airtime_s
                refused = False
        if refused:
            wait = self.retry_after_s(airtime_s, now)
            raise DutyCycleExceeded(
                f"duty cycle: {airtime_s * 1e3:.1f} ms more airtime would exceed the budget of "
                f"{self.fraction:.1%} of {self.window_s:g} s ({self.allowed_s:.2f} s on air; "
                f"{used:.2f} s used); fits again in {wait:.1f} s",
                airtime_s=airtime_s, used_s=used, allowed_s=self.allowed_s, retry_after_s=wait)
