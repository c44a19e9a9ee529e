"""The LD-OEM telegram protocol: the spec's worked frames, framing, profiles, and a small fuzz."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from dynslam.devices.lidar import protocol as P
from dynslam.devices.lidar.protocol import (
    FrameDecoder,
    LidarProtocolError,
    MotorMode,
    SensorMode,
    decode_frame,
    encode_frame,
    encode_profile,
    parse_profile,
)
from dynslam.errors import DynslamError
from dynslam.io.datasets import Scan

#: The spec's worked examples (whole frames), with the request that makes each.
WORKED = [
    ("GET_STATUS", (P.GET_STATUS,), "02 55 53 50 00 00 00 02 01 02 03"),
    ("TRANS_ROTATE", (P.TRANS_ROTATE, 0), "02 55 53 50 00 00 00 04 04 03 00 00 07"),
    ("TRANS_MEASURE", (P.TRANS_MEASURE,), "02 55 53 50 00 00 00 02 04 04 00"),
    ("GET_PROFILE", (P.GET_PROFILE, 0, 0x39FF), "02 55 53 50 00 00 00 06 03 01 00 00 39 FF C4"),
    ("CANCEL_PROFILE", (P.CANCEL_PROFILE,), "02 55 53 50 00 00 00 02 03 02 01"),
]


@pytest.mark.parametrize("name,args,hexframe", WORKED, ids=[w[0] for w in WORKED])
def test_worked_examples_byte_for_byte(name: str, args: tuple, hexframe: str) -> None:
    want = bytes.fromhex(hexframe)
    assert P.request(*args) == want
    assert encode_frame(want[8:-1]) == want
    frame = decode_frame(want)
    assert frame.payload == want[8:-1]
    assert (frame.service, frame.subcode) == args[0]


def test_worked_examples_through_the_decoder_in_one_byte_pieces() -> None:
    stream = b"".join(bytes.fromhex(w[2]) for w in WORKED)
    dec = FrameDecoder()
    frames = []
    for b in stream:
        frames += dec.feed(bytes((b,)))
    assert [f.payload for f in frames] == [bytes.fromhex(w[2])[8:-1] for w in WORKED]
    assert (dec.frames_ok, dec.frames_dropped, dec.garbage_bytes, dec.buffered) == (5, 0, 0, 0)


def test_errors_derive_from_the_project_error() -> None:
    assert issubclass(LidarProtocolError, DynslamError)
    assert issubclass(LidarProtocolError, ValueError)


def test_decode_frame_names_the_offset_of_the_fault() -> None:
    good = bytes.fromhex(WORKED[0][2])
    with pytest.raises(LidarProtocolError, match="offset 10: checksum 04"):
        decode_frame(good[:-1] + b"\x04")
    with pytest.raises(LidarProtocolError, match="offset 0: header"):
        decode_frame(b"\x03" + good[1:])
    with pytest.raises(LidarProtocolError, match="offset 4: payload length 9999"):
        decode_frame(good[:4] + (9999).to_bytes(4, "big") + good[8:])
    with pytest.raises(LidarProtocolError, match="shorter"):
        decode_frame(good[:5])


def test_decoder_resyncs_on_garbage_and_drops_bad_checksums() -> None:
    a = bytes.fromhex(WORKED[0][2])
    b = bytes.fromhex(WORKED[3][2])
    bad = b[:-1] + bytes((b[-1] ^ 0xFF,))
    false_header = b"\x02USP\xff\xff\xff\xff"  # impossible length: not a frame
    stream = b"junk\x02\x55" + a + false_header + bad + b"\x02US" + b + a
    dec = FrameDecoder()
    frames = dec.feed(stream)
    assert [f.payload for f in frames] == [a[8:-1], b[8:-1], a[8:-1]]
    assert dec.frames_ok == 3 and dec.frames_dropped == 1
    # Every byte is garbage or part of a good frame.
    assert dec.garbage_bytes == len(stream) - 2 * len(a) - len(b)
    assert frames[0].offset == 6 and frames[1].offset == 6 + len(a) + 8 + len(bad) + 3


def test_decoder_keeps_a_split_header_and_frame() -> None:
    frame = bytes.fromhex(WORKED[3][2])
    for cut in range(1, len(frame)):
        dec = FrameDecoder()
        assert dec.feed(b"xx" + frame[:cut]) == []
        assert dec.in_frame
        out = dec.feed(frame[cut:])
        assert len(out) == 1 and out[0].payload == frame[8:-1]
        assert dec.garbage_bytes == 2 and not dec.in_frame


def test_a_corrupt_length_does_not_swallow_the_next_frames() -> None:
    a = bytes.fromhex(WORKED[0][2])
    # A header whose length claims 100 bytes: the good frames inside it are found again.
    broken = a[:4] + (100).to_bytes(4, "big") + a[8:]
    stream = broken + a * 10 + b"\x00" * 60
    frames = FrameDecoder().feed(stream)
    assert len(frames) == 10


def test_discard_partial_counts_a_truncated_frame() -> None:
    frame = bytes.fromhex(WORKED[3][2])
    dec = FrameDecoder()
    dec.feed(frame[:9])
    assert dec.discard_partial() == 9
    assert dec.frames_truncated == 1 and not dec.in_frame
    assert dec.feed(frame)[0].payload == frame[8:-1]


def test_checksum_matches_a_plain_xor_for_all_sizes() -> None:
    rng = np.random.default_rng(1)
    for n in [0, 1, 7, 8, 63, 64, 65, 100, 5816]:
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        want = 0
        for v in data:
            want ^= v
        assert P.checksum(data) == want


def sector(n: int, start: int = 0, step: int = 8, t0: int = 100, **kw) -> dict:
    rng = np.random.default_rng(n)
    d = rng.integers(0, 30 * 256, n).astype(np.uint16)
    d[::7] = 0
    return {
        "number": kw.get("number", 0),
        "step_ticks": step,
        "t_start_ms": t0,
        "start_ticks": start,
        "distances": d,
        "echoes": kw.get("echoes"),
        "t_end_ms": t0 + 99,
        "end_ticks": start + step * (n - 1),
    }


def test_profile_0x39ff_layout_and_values() -> None:
    s = sector(720)
    payload = encode_profile([s], format=0x39FF, profile_sent=5, profile_count=42, status=0x03)
    # The spec: one sector of N points with 0x39FF is 30 + 2N payload bytes.
    assert len(payload) == 30 + 2 * 720
    assert payload[:6] == bytes.fromhex("83 01 39 FF 00 01")
    assert payload[6:12] == bytes.fromhex("00 05 00 2A 00 00")
    prof = parse_profile(payload)
    assert (prof.format, prof.profile_sent, prof.profile_count, prof.layer) == (0x39FF, 5, 42, 0)
    assert prof.sensor_mode == SensorMode.MEASURE and prof.motor_mode == MotorMode.OK
    (sec,) = prof.sectors
    assert (sec.number, sec.step_deg, sec.t_start_ms, sec.start_deg, sec.t_end_ms) == (0, 0.5, 100, 0.0, 199)
    assert sec.end_deg == 359.5 and sec.directions is None and sec.echoes is None
    np.testing.assert_array_equal(sec.distances, s["distances"])
    want = s["distances"] / 256.0
    assert np.isnan(prof.ranges[s["distances"] == 0]).all()
    np.testing.assert_allclose(prof.ranges[s["distances"] > 0], want[s["distances"] > 0])
    np.testing.assert_allclose(prof.angles, np.radians(0.5 * np.arange(720)))


def test_profile_0x3dff_with_echoes_and_several_sectors() -> None:
    echoes = np.arange(100, dtype=np.uint16)
    secs = [
        sector(100, start=16 * 10, step=4, echoes=echoes, number=1),
        sector(50, start=16 * 200, step=2, t0=65530, number=3),
    ]
    payload = encode_profile(secs, format=0x3DFF, profile_count=65535, status=0x93)
    prof = parse_profile(payload)
    assert prof.points == 150 and [s.number for s in prof.sectors] == [1, 3]
    np.testing.assert_array_equal(prof.sectors[0].echoes, echoes)
    np.testing.assert_array_equal(prof.sectors[1].echoes, np.zeros(50))
    np.testing.assert_allclose(prof.angles[:2], np.radians([10.0, 10.25]))
    np.testing.assert_allclose(prof.angles[100:102], np.radians([200.0, 200.125]))
    assert prof.sectors[1].t_start_ms == 65530
    # Motor mode 0x9 in the high nibble, reported numerically.
    assert prof.motor_mode == 0x9 and prof.sensor_mode == 3


def test_profile_with_per_point_directions() -> None:
    s = sector(10, start=0, step=8)
    s["directions"] = np.array([5760 - 16 * k for k in range(1, 11)])
    prof = parse_profile(encode_profile([s], format=0x3FFF))
    np.testing.assert_allclose(prof.angles, np.radians(360.0 - np.arange(1, 11)))


def test_two_byte_senstat_is_tolerated() -> None:
    payload = encode_profile([sector(4)], format=0x39FF, status=0x02)
    short = payload[:-4] + b"\x00\x02"
    assert parse_profile(short).sensor_mode == SensorMode.ROTATE


@pytest.mark.parametrize(
    "mutate,match",
    [
        (lambda p: p[:5], "shorter than 6"),
        (lambda p: b"\x83\x02" + p[2:], "not a scan profile"),
        (lambda p: p[:2] + b"\x79\xff" + p[4:], "offset 2: format 79FF sets undefined bits"),
        (lambda p: p[:4] + b"\x00\x09" + p[6:], "offset 4: 9 sectors"),
        (lambda p: p[:16] + b"\x0b\x42" + p[18:], "offset 16: sector 0 has 2882 points"),
        (lambda p: p[:100], "offset 22: sector 0 needs 1440 bytes"),
        (lambda p: p + b"\x00\x00", "2 bytes left over"),
        (lambda p: p[:-4], "before SENSTAT"),
    ],
)
def test_parse_profile_errors_name_the_offset(mutate, match: str) -> None:
    payload = encode_profile([sector(720)], format=0x39FF)
    with pytest.raises(LidarProtocolError, match=match):
        parse_profile(mutate(payload))


def test_profile_to_scan_for_the_pipeline() -> None:
    s = sector(720)
    prof = parse_profile(encode_profile([s], format=0x39FF, profile_count=7))
    prof.stamp = 12.5
    scan = prof.to_scan(range_min=0.1, range_max=30.0, index=3)
    assert isinstance(scan, Scan)
    assert scan.stamp == 12.5 and scan.index == 3 and len(scan) == 720
    valid = (s["distances"] > 0) & (s["distances"] / 256 > 0.1)
    np.testing.assert_array_equal(scan.valid, valid)
    assert scan.points_local().shape == (valid.sum(), 2)
    free = prof.to_scan(no_return=math.inf, angle_offset=-math.pi)
    assert np.isinf(free.ranges[s["distances"] == 0]).all()
    assert free.angles[0] == pytest.approx(-math.pi)


def test_status_decoding() -> None:
    assert P.decode_status(0x03) == (SensorMode.MEASURE, MotorMode.OK)
    assert P.decode_status(0x42) == (SensorMode.ROTATE, MotorMode.SPIN_TOO_LOW)
    assert P.decode_status(0xB4) == (SensorMode.ERROR, MotorMode.ERROR)
    assert P.decode_status(0x77) == (7, 7)  # unknown values stay numbers


def test_timestamps_unwrap() -> None:
    u = P.TimestampUnwrapper()
    raw = [65000, 65400, 264, 664, 1064]
    assert [u.unwrap(r) for r in raw] == [65000, 65400, 65800, 66200, 66600]
    # After a 70 s gap (by the host clock) the wrap during the gap is counted.
    assert u.unwrap(1064 + 70_000 - 65536, host_elapsed=70.0) == 66600 + 70_000


# ---------------------------------------------------------------------------------------------
# Fuzz (small; benches/fuzz_lidar.py runs 100,000 examples)

_FUZZ_PATH = Path(__file__).resolve().parents[1] / "benches" / "fuzz_lidar.py"
_spec = importlib.util.spec_from_file_location("fuzz_lidar", _FUZZ_PATH)
fuzz_lidar = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fuzz_lidar)


@settings(max_examples=300, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(fuzz_lidar.fuzz_inputs())
def test_fuzz_decoder_and_profile_parser(case) -> None:
    fuzz_lidar.fuzz_one(case)
