"""A simulated LoRa modem pair, opened like a serial port: ``lorasim://<channel>?...``.

Two ends open the same channel name (``side=host`` and ``side=robot``; without ``side`` the
first free of the two is taken) and talk to each other through an in-process, thread-safe
registry of channels. Each ``write()`` becomes one or more air packets of at most ``packet``
bytes (E32 transparent mode: 58), each delayed by the UART time in (at ``baud``), its LoRa
airtime (packets of one side are sent one after the other: the radio is half-duplex), the UART
time out and ``delay``; then each packet is lost with probability ``loss`` and each byte of it
corrupted (one random bit flipped) with probability ``corrupt``.

URL options (all optional; they describe the packets *this* end sends, so give the same options
to both ends for a symmetric channel)::

    side=host|robot  loss=0.0  corrupt=0.0  delay=0.0 (s)  seed=<int>  sf=7  bw=125000 (Hz)
    cr=5 (4/5)  preamble=8  packet=58  baud=9600

Time comes from the channel's clock (:meth:`Channel.set_clock`): by default real time
(``time.monotonic``), in which case ``read()`` honours the port's timeout. With a virtual clock
(tests, faster-than-real-time simulation) reads never block: they return what has arrived by
the clock's time, and the caller advances the clock.

pyserial finds this module through ``serial.protocol_handler_packages`` (see :func:`register`,
called on ``import dynslam.devices.radio``) as ``dynslam.devices.radio.protocol_lorasim``.
"""

from __future__ import annotations

import random
import threading
import time
import urllib.parse
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from dynslam.devices.radio.airtime import lora_airtime_s, uart_time_s

__all__ = ["Channel", "ChannelStats", "LoraSimSerial", "channel", "register", "reset"]

SIDES = ("host", "robot")
HANDLER_PACKAGE = "dynslam.devices.radio"


def register() -> None:
    """Make ``serial.serial_for_url("lorasim://...")`` work (idempotent)."""
    if HANDLER_PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(HANDLER_PACKAGE)


@dataclass
class SideConfig:
    loss: float = 0.0
    corrupt: float = 0.0
    delay: float = 0.0
    seed: int | None = None
    sf: int = 7
    bw: float = 125_000.0
    cr: int = 5
    preamble: int = 8
    packet: int = 58
    baud: int = 9600


@dataclass
class ChannelStats:
    """What one side sent."""

    writes: int = 0
    packets: int = 0
    packets_lost: int = 0
    bytes_sent: int = 0
    bytes_corrupted: int = 0
    airtime_s: float = 0.0
    dropped_no_receiver: int = 0


@dataclass
class _Side:
    config: SideConfig
    rng: random.Random
    is_open: bool = False
    busy_until: float = 0.0
    inbox: deque[tuple[float, bytes]] = field(default_factory=deque)  # (deliver_at, data)
    rx: bytearray = field(default_factory=bytearray)  # delivered, not read yet
    stats: ChannelStats = field(default_factory=ChannelStats)


class Channel:
    """One simulated radio channel between a ``host`` and a ``robot`` end."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.cond = threading.Condition()
        self.clock: Callable[[], float] = time.monotonic
        self.realtime = True
        self.sides: dict[str, _Side] = {s: _Side(SideConfig(), random.Random()) for s in SIDES}

    def set_clock(self, clock: Callable[[], float], realtime: bool | None = None) -> None:
        """Use ``clock`` for all timing; ``realtime=False`` (the default for any clock other than
        ``time.monotonic``) makes reads non-blocking."""
        with self.cond:
            self.clock = clock
            self.realtime = (clock is time.monotonic) if realtime is None else realtime
            self.cond.notify_all()

    def stats(self, side: str) -> ChannelStats:
        return self.sides[side].stats

    # -- used by the port -----------------------------------------------------------------------

    def _attach(self, side: str | None, config: SideConfig) -> str:
        with self.cond:
            if side is None:
                free = [s for s in SIDES if not self.sides[s].is_open]
                if not free:
                    raise SerialException(f"lorasim://{self.name}: both ends already open")
                side = free[0]
            if side not in SIDES:
                raise SerialException(f"lorasim://{self.name}: side must be host or robot, "
                                      f"not {side!r}")
            s = self.sides[side]
            if s.is_open:
                raise SerialException(f"lorasim://{self.name}: side {side} is already open")
            s.config = config
            s.rng = random.Random(config.seed)
            s.is_open = True
            s.inbox.clear()
            s.rx.clear()
            s.busy_until = 0.0
            return side

    def _detach(self, side: str) -> None:
        with self.cond:
            self.sides[side].is_open = False
            self.cond.notify_all()

    def _transmit(self, side: str, data: bytes) -> None:
        peer_name = SIDES[1 - SIDES.index(side)]
        with self.cond:
            me, peer = self.sides[side], self.sides[peer_name]
            cfg = me.config
            now = self.clock()
            me.stats.writes += 1
            uart_done = now
            for start in range(0, len(data), cfg.packet):
                packet = bytearray(data[start:start + cfg.packet])
                uart_done += uart_time_s(len(packet), cfg.baud)
                air = lora_airtime_s(len(packet), cfg.sf, cfg.bw, cfg.cr, cfg.preamble)
                tx_start = max(uart_done, me.busy_until)
                me.busy_until = tx_start + air
                me.stats.packets += 1
                me.stats.bytes_sent += len(packet)
                me.stats.airtime_s += air
                if cfg.loss > 0 and me.rng.random() < cfg.loss:
                    me.stats.packets_lost += 1
                    continue
                if cfg.corrupt > 0:
                    for i in range(len(packet)):
                        if me.rng.random() < cfg.corrupt:
                            packet[i] ^= 1 << me.rng.randrange(8)
                            me.stats.bytes_corrupted += 1
                if not peer.is_open:
                    me.stats.dropped_no_receiver += 1
                    continue
                deliver_at = me.busy_until + uart_time_s(len(packet), cfg.baud) + cfg.delay
                peer.inbox.append((deliver_at, bytes(packet)))
            self.cond.notify_all()

    def _collect(self, s: _Side, now: float) -> float | None:
        """Move packets that have arrived by ``now`` into ``rx``; the next arrival time."""
        nxt = None
        keep: deque[tuple[float, bytes]] = deque()
        for at, data in s.inbox:
            if at <= now:
                s.rx += data
            else:
                keep.append((at, data))
                nxt = at if nxt is None else min(nxt, at)
        s.inbox = keep
        return nxt

    def _read(self, side: str, size: int, timeout: float | None) -> bytes:
        with self.cond:
            s = self.sides[side]
            deadline = None if timeout is None else self.clock() + timeout
            while True:
                now = self.clock()
                nxt = self._collect(s, now)
                if len(s.rx) >= size or timeout == 0 or not self.realtime or not s.is_open:
                    break
                if deadline is not None and now >= deadline:
                    break
                waits = [w for w in (None if nxt is None else nxt - now,
                                     None if deadline is None else deadline - now)
                         if w is not None]
                self.cond.wait(max(min(waits), 0.0) + 1e-4 if waits else None)
            out = bytes(s.rx[:size])
            del s.rx[:size]
            return out

    def _in_waiting(self, side: str) -> int:
        with self.cond:
            s = self.sides[side]
            self._collect(s, self.clock())
            return len(s.rx)

    def _reset_input(self, side: str) -> None:
        with self.cond:
            s = self.sides[side]
            self._collect(s, self.clock())
            s.rx.clear()


_channels: dict[str, Channel] = {}
_registry_lock = threading.Lock()


def channel(name: str) -> Channel:
    """The channel of that name (created on first use)."""
    with _registry_lock:
        ch = _channels.get(name)
        if ch is None:
            ch = _channels[name] = Channel(name)
        return ch


def reset(name: str | None = None) -> None:
    """Forget a channel (or all): the next open starts afresh, on the real clock."""
    with _registry_lock:
        if name is None:
            _channels.clear()
        else:
            _channels.pop(name, None)


_OPTIONS = {"loss": float, "corrupt": float, "delay": float, "seed": int, "sf": int, "bw": float,
            "cr": int, "preamble": int, "packet": int, "baud": int}


def parse_url(url: str) -> tuple[str, str | None, SideConfig]:
    """``lorasim://name?opts`` -> (channel name, side or None, config)."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != "lorasim":
        raise SerialException(f"expected lorasim://<channel>?..., not {url!r}")
    name = (parts.netloc + parts.path).strip("/")
    if not name:
        raise SerialException(f"{url!r}: the channel name is missing (lorasim://<name>)")
    cfg = SideConfig()
    side = None
    for key, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items():
        value = values[-1]
        if key == "side":
            side = value
            continue
        conv = _OPTIONS.get(key)
        if conv is None:
            raise SerialException(f"{url!r}: unknown option {key!r} (known: side, "
                                  f"{', '.join(_OPTIONS)})")
        try:
            setattr(cfg, key, conv(value))
        except ValueError:
            raise SerialException(f"{url!r}: option {key}={value!r} is not a "
                                  f"{conv.__name__}") from None
    for key in ("loss", "corrupt"):
        if not 0.0 <= getattr(cfg, key) <= 1.0:
            raise SerialException(f"{url!r}: {key} must be in [0, 1]")
    if cfg.delay < 0:
        raise SerialException(f"{url!r}: delay must be >= 0")
    if not 1 <= cfg.packet <= 255:
        raise SerialException(f"{url!r}: packet must be 1..255 bytes")
    if not 6 <= cfg.sf <= 12 or not 5 <= cfg.cr <= 8 or cfg.bw <= 0 or cfg.baud <= 0:
        raise SerialException(f"{url!r}: sf 6..12, cr 5..8, bw > 0 and baud > 0 expected")
    return name, side, cfg


class LoraSimSerial(SerialBase):
    """pyserial port for ``lorasim://`` URLs (see the module's documentation)."""

    is_open: bool  # SerialBase's, which pyserial leaves untyped

    def __init__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
        self._channel: Channel | None = None
        self.side: str | None = None
        super().__init__(*args, **kwargs)

    @property
    def channel(self) -> Channel:
        if self._channel is None:
            raise PortNotOpenError()
        return self._channel

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        name, side, cfg = parse_url(self._port)
        ch = channel(name)
        self.side = ch._attach(side, cfg)
        self._channel = ch
        self.is_open = True

    def close(self) -> None:
        if self.is_open and self._channel is not None and self.side is not None:
            self._channel._detach(self.side)
        self.is_open = False

    def _reconfigure_port(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
        pass  # the modem's UART speed is the URL's baud option

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        return self.channel._in_waiting(self.side)  # type: ignore[arg-type]

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        if size <= 0:
            return b""
        return self.channel._read(self.side, size, self._timeout)  # type: ignore[arg-type]

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        data = bytes(data)
        if data:
            self.channel._transmit(self.side, data)  # type: ignore[arg-type]
        return len(data)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        self.channel._reset_input(self.side)  # type: ignore[arg-type]

    def reset_output_buffer(self) -> None:
        pass

    @property
    def out_waiting(self) -> int:
        return 0

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
