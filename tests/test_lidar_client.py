"""The LD-OEM client against the emulator on 127.0.0.1: start-up, streaming, faults, recovery."""

from __future__ import annotations

import argparse
import errno
import math
import os
import socket
import threading
import time

import numpy as np
import pytest

from dynslam import _core
from dynslam.cli.robot import _cmd_lidar_emulator, _lidar_emulator_arguments
from dynslam.devices.lidar import protocol as P
from dynslam.devices.lidar.client import LdOemClient
from dynslam.devices.lidar.emulator import ERROR_REPLY_MARK, LdOemEmulator
from dynslam.devices.lidar.protocol import LidarConnectionError, LidarDeviceError, LidarError, SensorMode
from dynslam.io.datasets import Scan

#: 20 Hz at 0.5 degrees is within the pulse caps over a 270-degree measuring area.
FAST = {"motor_hz": 20, "step_deg": 0.5, "sectors": [(0.0, 269.5)]}
TIMEOUTS = {"connect_timeout": 1.0, "reply_timeout": 1.0, "byte_timeout": 0.035, "stream_timeout": 0.4}


@pytest.fixture
def emu():
    e = LdOemEmulator("busy-hall", seed=0, **FAST).start()
    yield e
    e.stop()


def client(emu: LdOemEmulator, **kw) -> LdOemClient:
    opts = {**TIMEOUTS, "backoff_initial": 0.01, "backoff_max": 0.1, **kw}
    return LdOemClient("127.0.0.1", emu.port, **opts)


def counts(profiles) -> list[int]:
    return [p.profile_count for p in profiles]


def test_startup_sequence_and_no_flash_write(emu: LdOemEmulator) -> None:
    with client(emu) as c:
        c.start_streaming()
        next(c.profiles())
        assert c.identity["sensor_name"] == "LD-OEM1000"
        assert c.config is not None and (c.config.motor_hz, c.config.step_deg) == (20, 0.5)
        assert [f.function for f in c.sector_functions[:3]] == [3, 1, 0]
        assert c.sector_functions[0].stop_deg == 269.5
        assert c.ethernet["ip"] == "192.168.1.10"
    want = (
        [P.GET_STATUS]
        + [P.GET_IDENTIFICATION] * 11
        + [P.GET_CONFIGURATION] * 2
        + [P.GET_FUNCTION] * 8
        + [P.SET_SIGNAL, P.TRANS_ROTATE, P.TRANS_MEASURE, P.GET_PROFILE]
    )
    assert emu.requests[: len(want)] == want
    # close(): CANCEL_PROFILE, then back through ROTATE to IDLE.
    assert emu.requests[len(want) :] == [P.CANCEL_PROFILE, P.TRANS_ROTATE, P.TRANS_IDLE]
    assert P.SET_CONFIGURATION not in emu.requests and emu.flash_writes == 0


def test_flash_is_written_only_when_asked_explicitly(emu: LdOemEmulator) -> None:
    with client(emu) as c:
        with pytest.raises(LidarError, match="write_flash=True"):
            c.set_global_configuration(1, 10, 0.25)
        with pytest.raises(LidarError, match="write_flash=True"):
            c.set_global_configuration(1, 10, 0.25, write_flash="yes")  # type: ignore[arg-type]
        assert emu.flash_writes == 0 and P.SET_CONFIGURATION not in emu.requests
        cfg = c.set_global_configuration(2, 10, 0.25, write_flash=True)
        assert (cfg.sensor_id, cfg.motor_hz, cfg.step_deg) == (2, 10, 0.25)
    assert emu.flash_writes == 1


def test_streamed_scans_are_the_simulators_resampled(emu: LdOemEmulator) -> None:
    sim = _core.Simulator.scenario("busy-hall", 0)
    with client(emu, range_min=0.0, range_max=256.0) as c:
        c.start_streaming()
        scans = list(c.scans(5))
        stats = c.stats
    assert [s.index for s in scans] == [0, 1, 2, 3, 4]
    assert all(isinstance(s, Scan) and len(s) == 540 for s in scans)
    np.testing.assert_allclose(scans[0].angles, np.radians(0.5 * np.arange(540)))
    stamps = [s.stamp for s in scans]
    assert np.all(np.diff(stamps) > 0.02) and np.all(np.diff(stamps) < 0.2)  # 20 Hz, jitter
    for scan in scans:
        truth = sim.step()
        # The device's 0..269.5 degrees are the simulator's beams 360..719, 0..179.
        idx = (360 + np.arange(540)) % 720
        want = np.asarray(truth.ranges)[idx]
        no_return = (want >= sim.range_max) | (np.asarray(truth.labels)[idx] == -2)
        assert np.isnan(scan.ranges[no_return]).all()
        np.testing.assert_allclose(scan.ranges[~no_return], want[~no_return], atol=1 / 512 + 1e-12)
    assert stats.frames_dropped == stats.garbage_bytes == stats.reconnects == 0


def test_finer_step_and_echo_format() -> None:
    with LdOemEmulator(motor_hz=10, step_deg=0.25, sectors=[(10.0, 279.75)]) as emu:
        with client(emu) as c:
            c.start_streaming(format=P.FORMAT_RANGE_ECHO)
            prof = next(c.profiles())
    assert prof.format == 0x3DFF and prof.points == 1080
    (sec,) = prof.sectors
    assert sec.start_deg == 10.0 and sec.step_deg == 0.25 and sec.number == 1
    assert sec.echoes is not None and ((sec.echoes > 0) == (sec.distances > 0)).all()
    assert prof.sensor_mode == SensorMode.MEASURE and prof.motor_mode == P.MotorMode.OK


def test_mode_rule_and_error_replies(emu: LdOemEmulator) -> None:
    with client(emu) as c:
        assert c.sensor_mode == SensorMode.IDLE
        # IDLE -> MEASURE directly is refused; the reply keeps IDLE.
        f = c._request(P.TRANS_MEASURE)
        assert f.status()[0] == SensorMode.IDLE and f.word(6) != 0
        # Error replies (code|0x80, sub, FF FF, error): unknown service, unknown subcode,
        # wrong mode.
        with pytest.raises(LidarDeviceError, match="07 01 refused \\(error 1\\)"):
            c._request((0x07, 0x01))
        with pytest.raises(LidarDeviceError, match="03 09 refused \\(error 2\\)"):
            c._request((0x03, 0x09))
        with pytest.raises(LidarDeviceError, match="GET_PROFILE refused \\(error 3\\)"):
            c._request(P.GET_PROFILE, 0, 0x39FF)  # not in MEASURE
        assert ERROR_REPLY_MARK == 0xFFFF
        # The client follows the rule itself: streaming works from IDLE.
        c.start_streaming()
        assert c.sensor_mode == SensorMode.MEASURE
        assert emu.requests[-3:] == [P.TRANS_ROTATE, P.TRANS_MEASURE, P.GET_PROFILE]
        # Leaving MEASURE while streaming without CANCEL_PROFILE is refused by the device.
        f = c._request(P.TRANS_ROTATE, 0)
        assert f.status()[0] == SensorMode.MEASURE and f.word(6) != 0
    # The pulse caps: 20 Hz at 0.25 degrees exceeds the peak rate.
    with LdOemEmulator(motor_hz=10, step_deg=0.25) as slow:  # 360 degrees at 10 Hz: mean cap
        with client(slow) as c, pytest.raises(LidarDeviceError, match="mean pulse frequency"):
            c.start_streaming()
        with client(slow) as c, pytest.raises(LidarDeviceError, match="max pulse frequency"):
            c.start_streaming(motor_hz=20)
    with pytest.raises(LidarError, match="5..20"):
        client(emu).start_streaming(motor_hz=25)


def test_drop_mid_frame_reconnects_and_loses_nothing_complete(emu: LdOemEmulator) -> None:
    with client(emu) as c:
        c.start_streaming()
        emu.drop_after(4, mid_frame=True)
        got = list(c.profiles(14))
        stats = c.stats
    assert stats.reconnects == 1 and stats.connection_losses == 1
    assert stats.frames_truncated == 1
    assert len(emu.partial_counts) == 1
    sent = emu.sent_counts
    # Every profile the emulator finished sending arrived, in order, and nothing else.
    assert counts(got) == sent[: len(got)]
    assert emu.partial_counts[0] not in counts(got)
    # Contiguous apart from the profile cut in half.
    assert set(range(counts(got)[0], counts(got)[-1] + 1)) - set(counts(got)) == set(emu.partial_counts)
    assert np.all(np.diff([p.stamp for p in got]) > 0)


def test_drop_between_frames_after_n_profiles(emu: LdOemEmulator) -> None:
    with client(emu) as c:
        c.start_streaming()
        emu.drop_after(3)
        got = list(c.profiles(10))
        assert c.stats.reconnects == 1 and c.stats.frames_truncated == 0
    assert counts(got) == emu.sent_counts[:10]
    # The device made one profile while the link was down (dropped before sending it).
    assert c.stats.profiles_missed == counts(got)[-1] - counts(got)[0] + 1 - 10


def test_garbage_and_corrupt_frames_are_dropped_and_counted(emu: LdOemEmulator, caplog) -> None:
    with client(emu) as c:
        c.start_streaming()
        emu.garbage_after(1, b"\x02US\x02\x55\x53" + bytes(range(3, 100)))
        emu.corrupt_after(3, count=2, what="checksum")
        emu.corrupt_after(6, what="payload")
        emu.garbage_after(8, 500)
        with caplog.at_level("WARNING", logger="dynslam.devices.lidar"):
            got = list(c.profiles(12))
        stats = c.stats
    assert stats.reconnects == 0
    assert stats.frames_dropped == 3
    assert len(emu.corrupt_counts) == 3
    # Garbage counts every byte that was not in a good frame: the noise and the bad frames.
    bad_bytes = 3 * (9 + 30 + 2 * 540)
    assert stats.garbage_bytes == emu.garbage_sent + bad_bytes
    assert counts(got) == emu.sent_counts[:12]
    assert stats.profiles_missed == 3
    assert sum("dropped frame" in r.message for r in caplog.records) == 3


def test_stall_between_frames_is_detected_and_reconnected(emu: LdOemEmulator) -> None:
    with client(emu) as c:
        c.start_streaming()
        emu.stall_after(2, seconds=2.0)
        t0 = time.monotonic()
        got = list(c.profiles(8))
        elapsed = time.monotonic() - t0
        stats = c.stats
    assert stats.stream_timeouts == 1 and stats.reconnects == 1
    assert elapsed < 1.8  # reconnected before the stall ended
    assert counts(got) == emu.sent_counts[:8]


def test_stall_mid_frame_trips_the_byte_timeout(emu: LdOemEmulator) -> None:
    with client(emu) as c:
        c.start_streaming()
        emu.stall_after(2, seconds=2.0, mid_frame=True)
        got = list(c.profiles(8))
        stats = c.stats
    assert stats.byte_timeouts == 1 and stats.frames_truncated == 1
    assert stats.stream_timeouts == 1 and stats.reconnects == 1
    assert emu.partial_counts[0] not in counts(got)
    assert counts(got) == emu.sent_counts[:8]


def test_backoff_through_refused_connections(emu: LdOemEmulator) -> None:
    with client(emu, backoff_initial=0.02, backoff_max=0.05) as c:
        c.start_streaming()
        emu.reject_connections(3)
        emu.drop_after(1)
        got = list(c.profiles(5))
        assert c.stats.reconnect_failures == 3 and c.stats.reconnects == 1
    assert counts(got) == emu.sent_counts[:5]


def test_gives_up_after_max_attempts_and_without_reconnect(emu: LdOemEmulator) -> None:
    c = client(emu, max_reconnect_attempts=2)
    c.start_streaming()
    emu.reject_connections(10)
    emu.drop_after(1)
    with pytest.raises(LidarConnectionError, match="gave up after 2"):
        list(c.profiles(10))
    c.close()
    emu.clear_faults()
    c = client(emu, reconnect=False)
    c.start_streaming()
    emu.drop_after(1)
    with pytest.raises(LidarConnectionError, match="closed by the device"):
        list(c.profiles(10))
    c.close()


def test_connect_timeout_and_refusal() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(LidarConnectionError, match="cannot connect"):
        LdOemClient("127.0.0.1", port, connect_timeout=0.2).connect()


def test_reply_timeout_on_a_silent_server() -> None:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    try:
        c = LdOemClient("127.0.0.1", srv.getsockname()[1], reply_timeout=0.2)
        t0 = time.monotonic()
        with pytest.raises(P.LidarTimeoutError, match="reply to GET_STATUS"):
            c.connect()
        assert 0.15 < time.monotonic() - t0 < 1.0
    finally:
        srv.close()


def test_timestamps_unwrap_across_the_u16_wrap() -> None:
    with LdOemEmulator(clock_start_ms=65_300, **FAST) as emu:
        with client(emu) as c:
            c.start_streaming()
            got = list(c.profiles(12))
    raw = [p.t_start_ms for p in got]
    assert any(b < a for a, b in zip(raw, raw[1:]))  # the raw clock wrapped
    stamps = np.array([p.stamp for p in got])
    assert np.all(np.diff(stamps) > 0) and np.all(np.diff(stamps) < 0.2)
    assert stamps[-1] > 65.536


def test_close_from_another_thread_ends_the_iterator(emu: LdOemEmulator) -> None:
    c = client(emu)
    c.start_streaming()
    threading.Timer(0.3, c.close).start()
    n = sum(1 for _ in c.profiles())
    assert 1 <= n <= 20


def test_scans_feed_the_detector(emu: LdOemEmulator) -> None:
    from dynslam.perception.detection import Detector

    det = Detector()
    with client(emu, range_min=0.1, range_max=30.0, no_return=math.inf) as c:
        c.start_streaming()
        for scan in c.scans(5):
            det.update(scan, pose=np.zeros(3))


def test_emulator_command_line_functions() -> None:
    parser = argparse.ArgumentParser()
    _lidar_emulator_arguments(parser)
    args = parser.parse_args(["--port", "0", "--scenario", "static-scene", "--duration", "0.2"])
    assert _cmd_lidar_emulator(args) == 0


def test_emulator_validates_its_configuration() -> None:
    with pytest.raises(LidarError, match="5..20"):
        LdOemEmulator(motor_hz=30)
    with pytest.raises(LidarError, match="0.125"):
        LdOemEmulator(step_deg=0.3)


@pytest.mark.parametrize("port", [-1, 65536, 99999])
def test_emulator_rejects_a_port_out_of_range(port: int, capsys) -> None:
    from dynslam import cli

    want = f"lidar emulator 127.0.0.1:{port}: port {port} is out of 0..65535 (0: any free port)"
    with pytest.raises(LidarError) as e:
        LdOemEmulator(port=port)
    assert str(e.value) == want
    # The command line: one line naming the port and exit status 2, not an OverflowError.
    assert cli.main(["lidar-emulator", "--port", str(port), "--duration", "0"]) == 2
    assert capsys.readouterr().err == f"dynslam: error: {want}\n"


def test_emulator_names_the_address_it_cannot_listen_on(capsys) -> None:
    from dynslam import cli

    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        want = f"lidar emulator: cannot listen on 127.0.0.1:{port}: {os.strerror(errno.EADDRINUSE)}"
        with pytest.raises(LidarError) as e:
            LdOemEmulator(port=port, **FAST).start()
        assert str(e.value) == want
        assert isinstance(e.value.__cause__, OSError) and e.value.__cause__.errno == errno.EADDRINUSE
        assert cli.main(["lidar-emulator", "--port", str(port), "--duration", "0"]) == 2
        assert capsys.readouterr().err == f"dynslam: error: {want}\n"


@pytest.mark.parametrize("port", [0, 65536])
def test_client_rejects_a_port_out_of_range(port: int) -> None:
    with pytest.raises(LidarError) as e:
        LdOemClient("127.0.0.1", port)
    assert str(e.value) == f"ld-oem 127.0.0.1:{port}: port {port} is out of 1..65535"
