"""The LD-OEM client against a scripted hostile device: valid frames that carry no scan must not
keep a stream alive, and a run of unparseable profiles is a fault that reconnects.

The device here is a small TCP server written for these tests (not the emulator): it answers
the start-up and stream requests plausibly, then sends whatever frames its script gives, so a
test controls exactly what the client sees on each connection. Every test closes the client
from a timer thread after a few seconds, so a client that blocks for good fails the test
instead of hanging the suite.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from dynslam.devices.lidar import protocol as P
from dynslam.devices.lidar.client import LdOemClient
from dynslam.devices.lidar.protocol import LidarConnectionError, SensorMode

#: Seconds after which a test's client is closed from another thread (ends a blocked iterator).
WATCHDOG = 8.0


def good(count: int) -> bytes:
    """A well-formed 0x39FF profile frame with PROFILECOUNT ``count`` (8 points at 2 m)."""
    sector = {
        "number": 0,
        "step_ticks": 8,
        "t_start_ms": 10 * count,
        "start_ticks": 0,
        "distances": np.full(8, 512),
        "t_end_ms": 10 * count + 5,
        "end_ticks": 56,
    }
    return P.encode_frame(P.encode_profile([sector], profile_sent=count, profile_count=count))


def bad(count: int) -> bytes:
    """A profile frame with a good checksum whose payload does not parse: ``good(count)``'s
    payload cut short (ENDDIR and SENSTAT missing), as a buggy firmware might send it."""
    payload = P.decode_frame(good(count)).payload
    return P.encode_frame(payload[:-6])


#: Valid frames that are not profiles: an unsolicited GET_STATUS reply and a bare GET_PROFILE
#: acknowledgement (format word only).
STATUS_NOISE = P.encode_frame(bytes((0x81, 0x02, 0, 0, 0, SensorMode.MEASURE)))
ACK_NOISE = P.encode_frame(bytes((0x83, 0x01, 0x39, 0xFF)))


def _reply(p: bytes, mode: int) -> tuple[bytes, int]:
    """The device's reply to request payload ``p`` in sensor mode ``mode``, and the new mode."""
    service = (p[0], p[1])
    head = bytes((p[0] | P.REPLY_BIT, p[1]))
    arg = int.from_bytes(p[2:4], "big") if len(p) >= 4 else 0
    if service == P.GET_IDENTIFICATION:
        return head + b"hostile\0", mode
    if service == P.SET_SIGNAL:
        return head + P.words(0), mode
    if service == P.GET_CONFIGURATION:
        return head + P.words(arg, 1, 10, 8), mode
    if service == P.GET_FUNCTION:
        measuring = arg == 0
        return head + P.words(arg, 3 if measuring else 0, 5752 if measuring else 0), mode
    if service == P.GET_PROFILE:
        return head + p[4:6], mode
    targets = {P.TRANS_IDLE: SensorMode.IDLE, P.TRANS_ROTATE: SensorMode.ROTATE, P.TRANS_MEASURE: SensorMode.MEASURE}
    mode = targets.get(service, mode)
    # GET_STATUS, TRANS_* and CANCEL_PROFILE: status in byte 5 (motor OK), return code 0.
    return head + bytes((0, 0, 0, mode)) + P.words(0), mode


class HostileDevice:
    """A scripted LD-OEM on 127.0.0.1 (ephemeral :attr:`port`).

    On its ``k``-th connection (from 0) it answers requests like a device and, from the
    GET_PROFILE request on, sends the frames of ``script(k)`` one every ``period`` seconds;
    when the script ends it goes quiet (still answering). CANCEL_PROFILE stops the script.
    """

    def __init__(self, script: Callable[[int], Iterable[bytes]], period: float = 0.01) -> None:
        self.script = script
        self.period = period
        #: time.monotonic() of each accepted connection.
        self.accepted: list[float] = []
        #: (connection, time.monotonic(), frame) of every script frame sent.
        self.sent: list[tuple[int, float, bytes]] = []
        self._srv = socket.create_server(("127.0.0.1", 0))
        self._srv.settimeout(0.05)
        self.port = self._srv.getsockname()[1]
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._accept, daemon=True)]
        self._threads[0].start()

    def close(self) -> None:
        """Stops the server and its connection threads."""
        self._stop.set()
        for t in list(self._threads):
            t.join(2.0)
        self._srv.close()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except (TimeoutError, socket.timeout):
                continue
            self.accepted.append(time.monotonic())
            t = threading.Thread(target=self._serve, args=(conn, len(self.accepted) - 1), daemon=True)
            self._threads.append(t)
            t.start()

    def _serve(self, conn: socket.socket, k: int) -> None:
        decoder = P.FrameDecoder()
        mode = SensorMode.IDLE
        frames: Iterator[bytes] | None = None
        due = 0.0
        with conn:
            try:
                while not self._stop.is_set():
                    wait = max(0.0, due - time.monotonic()) if frames is not None else 0.05
                    if select.select([conn], [], [], min(wait, 0.05))[0]:
                        data = conn.recv(65536)
                        if not data:
                            return
                        for f in decoder.feed(data):
                            reply, mode = _reply(f.payload, mode)
                            conn.sendall(P.encode_frame(reply))
                            if (f.service, f.subcode) == P.GET_PROFILE:
                                frames, due = iter(self.script(k)), time.monotonic()
                            elif (f.service, f.subcode) == P.CANCEL_PROFILE:
                                frames = None
                    if frames is not None and time.monotonic() >= due:
                        frame = next(frames, None)
                        if frame is None:
                            frames = None
                            continue
                        conn.sendall(frame)
                        self.sent.append((k, time.monotonic(), frame))
                        due += self.period
            except OSError:
                return  # the client dropped this connection (it reconnected or closed)


@pytest.fixture
def device_factory():
    devices: list[HostileDevice] = []

    def make(script: Callable[[int], Iterable[bytes]], period: float = 0.01) -> HostileDevice:
        dev = HostileDevice(script, period)
        devices.append(dev)
        return dev

    yield make
    for dev in devices:
        dev.close()


def make_client(dev: HostileDevice, **kw) -> LdOemClient:
    opts = {
        "connect_timeout": 1.0,
        "reply_timeout": 1.0,
        "backoff_initial": 0.01,
        "backoff_max": 0.1,
        **kw,
    }
    return LdOemClient("127.0.0.1", dev.port, **opts)


@contextmanager
def watchdog(client: LdOemClient, seconds: float = WATCHDOG):
    """Closes ``client`` from another thread after ``seconds`` unless the block ended."""
    timer = threading.Timer(seconds, client.close)
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def profile_counts(scans) -> list[int]:
    """PROFILECOUNT of each scan, from its origin ``ld-oem://host:port#count``."""
    return [int(s.origin.rsplit("#", 1)[1]) for s in scans]


def forever(frame: Callable[[int], bytes], start: int) -> Iterator[bytes]:
    """``frame(start)``, ``frame(start + 1)``, ... without end."""
    n = start
    while True:
        yield frame(n)
        n += 1


def test_the_scripted_frames_are_what_they_claim() -> None:
    assert P.decode_frame(good(7)).is_profile and P.parse_profile(P.decode_frame(good(7)).payload).profile_count == 7
    bad_frame = P.decode_frame(bad(7))  # the checksum is good: the frame itself is valid
    assert bad_frame.is_profile
    with pytest.raises(P.LidarProtocolError, match="ENDDIR"):
        P.parse_profile(bad_frame.payload)
    for noise in (STATUS_NOISE, ACK_NOISE):
        assert not P.decode_frame(noise).is_profile


@pytest.mark.parametrize("flood", ["non-profile frames", "a repeated profile"])
def test_frames_without_scans_stall_and_reconnect(device_factory, flood: str) -> None:
    """After two scans the first connection carries only valid frames that yield no scan; the
    stall timer, counting scans only, must drop it and reconnect."""

    def script(k: int) -> Iterator[bytes]:
        if k > 0:  # the reconnections: a healthy device (this never ends)
            yield from forever(good, 100 * k + 1)
        yield good(1)
        yield good(2)
        while True:
            if flood == "non-profile frames":
                yield STATUS_NOISE
                yield ACK_NOISE
            else:
                yield good(2)  # the same PROFILECOUNT again and again: dropped as duplicates

    dev = device_factory(script)
    c = make_client(dev, stream_timeout=1.0)
    t0 = time.monotonic()
    with watchdog(c), c:
        c.start_streaming()
        scans = list(c.scans(4))
        stats = c.stats.to_dict()
    elapsed = time.monotonic() - t0
    assert profile_counts(scans) == [1, 2, 101, 102]
    assert [s.index for s in scans] == [0, 1, 2, 3]
    assert len(dev.accepted) == 2
    assert stats["stream_timeouts"] == 1 and stats["connection_losses"] == 1 and stats["reconnects"] == 1
    if flood == "non-profile frames":
        assert stats["frames_unexpected"] > 0
    else:
        assert stats["profiles_duplicate"] > 0
    # The stall is measured from the last scan, so the reconnection came no sooner than
    # stream_timeout after the device sent it, and well before the watchdog.
    last_scan_sent = min(t for k, t, f in dev.sent if k == 0 and f == good(2))
    assert 1.0 <= dev.accepted[1] - last_scan_sent < 1.0 + 3.0
    assert elapsed < WATCHDOG - 1.0


def test_a_run_of_unparseable_profiles_is_a_fault_and_reconnects(device_factory) -> None:
    """Bad profiles, arriving well within the stall time-out, are counted; a run of
    ``max_bad_profiles`` of them drops the connection (the stall timer is too long to be the
    cause here)."""

    def script(k: int) -> Iterator[bytes]:
        if k > 0:  # the reconnections: a healthy device (this never ends)
            yield from forever(good, 100 * k + 1)
        yield good(1)
        yield good(2)
        yield from forever(bad, 3)

    dev = device_factory(script)
    c = make_client(dev, stream_timeout=30.0, max_bad_profiles=5)
    with watchdog(c), c:
        c.start_streaming()
        scans = list(c.scans(4))
        stats = c.stats.to_dict()
    assert profile_counts(scans) == [1, 2, 101, 102]
    assert len(dev.accepted) == 2
    assert stats["bad_profile_faults"] == 1
    assert stats["profiles_bad"] >= 5
    assert stats["connection_losses"] == 1 and stats["reconnects"] == 1
    assert stats["stream_timeouts"] == 0


def test_bad_profiles_are_reported_without_reconnect_and_keep_the_scans(device_factory) -> None:
    def script(k: int) -> Iterator[bytes]:
        yield good(1)
        yield good(2)
        yield from forever(bad, 3)

    dev = device_factory(script)
    c = make_client(dev, stream_timeout=30.0, max_bad_profiles=3, reconnect=False)
    got = []
    with watchdog(c), c:
        c.start_streaming()
        with pytest.raises(LidarConnectionError, match=r"127\.0\.0\.1:\d+: 3 profiles in a row did not parse"):
            for scan in c.scans():
                got.append(scan)
        assert not c.streaming and not c.connected
    assert profile_counts(got) == [1, 2]
    assert c.stats.bad_profile_faults == 1 and c.stats.profiles_bad >= 3
    assert len(dev.accepted) == 1


def test_good_profiles_among_bad_ones_keep_the_connection(device_factory) -> None:
    """Runs of bad profiles (and other frames) shorter than ``max_bad_profiles`` between good
    ones: every good profile becomes a scan, nothing reconnects, and every bad frame is
    counted, many more in total than ``max_bad_profiles``."""

    def script(k: int) -> Iterator[bytes]:
        for n in range(1, 11):
            if n > 1:
                # Three bad profiles in a row, with a non-profile frame among them.
                yield from (bad(n), bad(n), STATUS_NOISE, bad(n))
            yield good(n)

    dev = device_factory(script)
    c = make_client(dev, stream_timeout=2.0, max_bad_profiles=4)
    with watchdog(c), c:
        c.start_streaming()
        scans = list(c.scans(10))
        stats = c.stats.to_dict()
    assert profile_counts(scans) == list(range(1, 11))
    assert len(dev.accepted) == 1
    assert stats["profiles_bad"] == 27 and stats["frames_unexpected"] == 9
    assert stats["bad_profile_faults"] == stats["connection_losses"] == stats["reconnects"] == 0
    assert stats["stream_timeouts"] == 0


def test_a_slow_consumer_is_not_a_stalled_device(device_factory) -> None:
    """Time the caller spends away from the iterator is not the device's silence: the
    profiles waiting in the socket are read, not taken for a stall."""
    dev = device_factory(lambda k: forever(good, 100 * k + 1), period=0.02)
    c = make_client(dev, stream_timeout=1.0)
    got = []
    with watchdog(c), c:
        c.start_streaming()
        for scan in c.scans(5):
            got.append(scan)
            if len(got) == 2:
                time.sleep(2.0)  # twice the stall time-out
        stats = c.stats.to_dict()
    assert profile_counts(got) == [1, 2, 3, 4, 5]
    assert stats["stream_timeouts"] == stats["reconnects"] == 0
    assert len(dev.accepted) == 1


def test_max_bad_profiles_is_validated() -> None:
    with pytest.raises(P.LidarError, match="max_bad_profiles must be an integer >= 1, got 0"):
        LdOemClient("127.0.0.1", 1, max_bad_profiles=0)
