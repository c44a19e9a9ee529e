"""LoRa command link, the pieces: COBS, CRC, frames, replay guard, counter files, airtime, duty
cycle, keys."""

from __future__ import annotations

import math
import os
import stat

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynslam import DynslamError
from dynslam.devices.radio import frames as fr
from dynslam.devices.radio.airtime import DutyCycleBudget, DutyCycleExceeded, lora_airtime_s
from dynslam.devices.radio.frames import (
    Ack,
    AckResult,
    CounterFileError,
    Deframer,
    FileCounter,
    Frame,
    FrameError,
    Heartbeat,
    JoinAccept,
    JoinRequest,
    Mode,
    ReplayGuard,
    SessionReset,
    Status,
    StatusRequest,
    Stop,
    Velocity,
    Waypoints,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode_frame,
    frame_ref,
)
from dynslam.devices.radio.keys import KeyFileError, load_key, write_key_file

KEY = os.urandom(32)

STATUS = Status(9, 12.345, -3.5, 3.0, 0.25, -0.1, 0.5, Mode.WAYPOINTS, 77, 8, Waypoints.TYPE,
                False, 4)
MESSAGES = [
    Velocity(0.3, -0.2, 0.75),
    Waypoints(7, 0, False, tuple((i * 1.5, -i * 0.25, None) for i in range(9))),
    Waypoints(7, 1, True, tuple((i * 1.0, 2.0, 0.1 * i if i % 2 else None) for i in range(6))),
    Waypoints(8, 0, True, ()),
    Stop(),
    StatusRequest(),
    Heartbeat(),
    Ack(123456, AckResult.DUPLICATE),
    STATUS,
    JoinRequest(bytes(range(1, 17))),
    JoinAccept(bytes(range(1, 17)), bytes(range(0xF0, 0x100))),
    SessionReset(77, b"\x00\x01\x02\x03\x04\x05\x06\x07"),
]


# ---------------------------------------------------------------------------------------------
# COBS and CRC


def test_crc_check_value() -> None:
    assert fr.crc16(b"123456789") == 0x29B1


@given(st.binary(max_size=600))
@settings(max_examples=300, deadline=None)
def test_cobs_round_trip_without_zeros(data: bytes) -> None:
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


@pytest.mark.parametrize("data", [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33",
                                  bytes(range(1, 256)), b"\x01" * 254, b"\x01" * 255])
def test_cobs_known_edges(data: bytes) -> None:
    assert cobs_decode(cobs_encode(data)) == data


def test_cobs_errors_name_the_offset() -> None:
    with pytest.raises(FrameError, match=r"^byte 0: COBS: block code 5 runs past") as exc:
        cobs_decode(b"\x05\x01\x02")
    assert exc.value.reason == "cobs" and exc.value.offset == 0
    with pytest.raises(FrameError, match=r"^byte 2: COBS: 0x00") as exc:
        cobs_decode(b"\x03\x01\x00")
    assert exc.value.offset == 2


# ---------------------------------------------------------------------------------------------
# Frames


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: type(m).__name__)
def test_every_message_round_trips_within_one_packet(msg: fr.Message) -> None:
    data = encode_frame(msg, 42, KEY)
    assert data.endswith(b"\x00") and 0 not in data[:-1]
    assert len(data) <= fr.MAX_FRAME_BYTES
    frame = decode_frame(data, KEY)
    assert frame.counter == 42
    got = frame.message
    if isinstance(msg, Status):
        assert got.x == pytest.approx(msg.x) and got.theta == pytest.approx(msg.theta)
        assert got.mode == msg.mode and got.battery_pct == 77
        assert got.waypoints_left == 4 and got.last_type == Waypoints.TYPE
    elif isinstance(msg, Waypoints):
        assert (got.path_id, got.chunk, got.last) == (msg.path_id, msg.chunk, msg.last)
        for p, q in zip(got.points, msg.points):
            assert p[:2] == pytest.approx(q[:2], abs=0.005)
            assert (p[2] is None) == (q[2] is None)
            if q[2] is not None:
                assert p[2] == pytest.approx(q[2], abs=1e-4)
    else:
        assert got == msg


def test_frame_sizes_on_the_air() -> None:
    # header 6 + payload + tag 8 + crc 2, +1 COBS, +1 delimiter
    assert len(encode_frame(Velocity(0, 0, 0), 1, KEY)) == 24
    assert len(encode_frame(Heartbeat(), 1, KEY)) == 18
    assert len(encode_frame(Ack(1), 1, KEY)) == 23
    assert len(encode_frame(STATUS, 1, KEY)) == 47
    full = Waypoints(1, 0, True, tuple((1.0, 2.0, None) for _ in range(9)))
    assert len(encode_frame(full, 1, KEY)) == 58
    assert fr.MAX_PAYLOAD_BYTES == 40
    # The handshake: a 16-byte nonce each way, one E32 packet each.
    nonce = b"\x01" * 16
    assert len(encode_frame(JoinRequest(nonce), 1, KEY)) == 34
    assert len(encode_frame(JoinAccept(nonce, nonce), 1, KEY)) == 50
    assert len(encode_frame(SessionReset(1, b"\x01" * 8), 1, KEY)) == 30
    with pytest.raises(FrameError, match="host_nonce of 8 bytes"):
        encode_frame(JoinRequest(b"\x01" * 8), 1, KEY)


def test_keys_are_chosen_per_type_and_a_failed_tag_names_its_frame() -> None:
    session = os.urandom(32)
    keys = lambda t: (KEY,) if t in fr.HANDSHAKE_TYPES else (os.urandom(32), session)  # noqa: E731
    frame = decode_frame(encode_frame(Stop(), 9, session), keys)
    assert frame.key_index == 1 and frame.message == Stop()
    assert decode_frame(encode_frame(JoinRequest(b"\x02" * 16), 3, KEY), keys).key_index == 0
    # A command under the long-term key is not accepted: only the handshake is.
    data = encode_frame(Velocity(0.4, 0, 0), 5, KEY)
    with pytest.raises(FrameError, match="another session") as exc:
        decode_frame(data, keys)
    assert exc.value.reason == "mac" and exc.value.ref == (Velocity.TYPE, 5, frame_ref(data)[1])
    assert frame_ref(data)[0] == 5
    with pytest.raises(FrameError) as exc:  # no session key at all
        decode_frame(data, lambda t: ())
    assert exc.value.reason == "mac"


def test_values_that_do_not_fit_are_refused_when_encoding() -> None:
    with pytest.raises(FrameError, match="vx = 40"):
        encode_frame(Velocity(40.0, 0, 0), 1, KEY)
    with pytest.raises(FrameError, match="not finite"):
        encode_frame(Velocity(math.nan, 0, 0), 1, KEY)
    with pytest.raises(FrameError, match="10 waypoints do not fit"):
        encode_frame(Waypoints(1, 0, True, tuple((0.0, 0.0, None) for _ in range(10))), 1, KEY)
    with pytest.raises(FrameError, match=r"points\[0\].x = 400"):
        encode_frame(Waypoints(1, 0, True, ((400.0, 0.0, None),)), 1, KEY)
    with pytest.raises(FrameError, match="counter = 0"):
        encode_frame(Stop(), 0, KEY)
    with pytest.raises(FrameError, match="counter"):
        encode_frame(Stop(), 2**32, KEY)


def test_frame_error_is_the_project_error() -> None:
    assert issubclass(FrameError, DynslamError)
    assert issubclass(FrameError, ValueError)


def test_every_flipped_bit_is_caught() -> None:
    data = encode_frame(Velocity(0.5, 0.0, 0.1), 77, KEY)
    for i in range(len(data) - 1):
        for bit in range(8):
            bad = bytearray(data)
            bad[i] ^= 1 << bit
            with pytest.raises(FrameError) as exc:
                decode_frame(bytes(bad), KEY)
            assert exc.value.reason in ("crc", "cobs", "length")


def test_crc_error_names_its_offset() -> None:
    raw = bytearray(cobs_decode(encode_frame(Stop(), 5, KEY)[:-1]))
    raw[3] ^= 0xFF
    with pytest.raises(FrameError, match=r"^byte 14: CRC") as exc:
        decode_frame(cobs_encode(bytes(raw)), KEY)
    assert exc.value.reason == "crc" and exc.value.category == "crc"


def _reframe(raw: bytes) -> bytes:
    """A frame with a valid CRC over ``raw`` (header + payload + tag)."""
    return cobs_encode(raw + fr.crc16(raw).to_bytes(2, "little"))


def test_wrong_key_is_a_mac_error() -> None:
    data = encode_frame(Velocity(0.1, 0, 0), 3, os.urandom(32))
    with pytest.raises(FrameError, match="authentication tag") as exc:
        decode_frame(data, KEY)
    assert exc.value.reason == "mac" and exc.value.offset == 12


def test_tampered_payload_with_fixed_crc_is_a_mac_error() -> None:
    raw = bytearray(cobs_decode(encode_frame(Velocity(0.1, 0, 0), 3, KEY)[:-1])[:-2])
    raw[6] ^= 0x40  # vx
    with pytest.raises(FrameError) as exc:
        decode_frame(_reframe(bytes(raw)), KEY)
    assert exc.value.reason == "mac"


def test_header_checks() -> None:
    raw = bytearray(cobs_decode(encode_frame(Stop(), 3, KEY)[:-1])[:-2])
    bad = bytearray(raw)
    bad[0] = 2
    with pytest.raises(FrameError, match="version 2") as exc:
        decode_frame(_reframe(bytes(bad)), KEY)
    assert exc.value.offset == 0 and exc.value.category == "malformed"
    bad = bytearray(raw)
    bad[1] = 0x44
    with pytest.raises(FrameError, match="type 0x44 unknown"):
        decode_frame(_reframe(bytes(bad)), KEY)
    with pytest.raises(FrameError, match="shorter than"):
        decode_frame(_reframe(b"\x01\x03\x00"), KEY)
    with pytest.raises(FrameError, match="empty"):
        decode_frame(b"\x00", KEY)


def test_direction_is_checked() -> None:
    ack = encode_frame(Ack(3), 3, KEY)
    with pytest.raises(FrameError, match="other way") as exc:
        decode_frame(ack, KEY, expect_from_robot=False)
    assert exc.value.reason == "direction"
    assert decode_frame(ack, KEY, expect_from_robot=True).message == Ack(3)


def test_authentic_but_wrong_payload_length_is_malformed() -> None:
    body = fr._HEADER.pack(fr.VERSION, Velocity.TYPE, 9) + b"\x01\x02"
    raw = body + fr._tag(KEY, body)
    with pytest.raises(FrameError, match="Velocity payload of 2 bytes, expected 6") as exc:
        decode_frame(_reframe(raw), KEY)
    assert exc.value.offset == 6 and exc.value.category == "malformed"


def test_deframer_splits_a_stream_and_drops_overlong_runs() -> None:
    a = encode_frame(Stop(), 1, KEY)
    b = encode_frame(Velocity(0.1, 0, 0), 2, KEY)
    d = Deframer()
    got = []
    stream = b"\x00" + a + b"\x07" * 100 + b"\x00" + b
    for i in range(0, len(stream), 5):  # in dribbles
        got += d.feed(stream[i:i + 5])
    assert got[0] == a[:-1] and got[2] == b[:-1]
    assert isinstance(got[1], FrameError) and got[1].reason == "length"
    assert [decode_frame(x, KEY).counter for x in (got[0], got[2])] == [1, 2]


# ---------------------------------------------------------------------------------------------
# Replay guard and counters


def test_replay_guard() -> None:
    g = ReplayGuard(max_duplicates=2)
    f5 = Frame(5, Stop())
    assert g.check(f5) == "fresh"
    assert g.check(f5) == "duplicate"
    assert g.check(f5) == "duplicate"
    with pytest.raises(FrameError, match="counter 5 not above the last accepted 5"):
        g.check(f5)  # beyond max_duplicates: a replayer
    with pytest.raises(FrameError) as exc:
        g.check(Frame(4, Stop()))
    assert exc.value.reason == "replay"
    with pytest.raises(FrameError):
        g.check(Frame(5, Velocity(0, 0, 0)))  # same counter, other content
    assert g.check(Frame(9, Stop())) == "fresh"


def test_file_counter_never_repeats_across_restarts(tmp_path) -> None:
    path = tmp_path / "tx.counter"
    c = FileCounter(path, reserve=10)
    used = [c.next() for _ in range(13)]
    assert used == list(range(1, 14))
    assert int(path.read_text()) == 20  # reserved up to
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tx.counter"]  # no temporary left
    c2 = FileCounter(path, reserve=10)  # restart (or crash) after 13
    assert c2.next() == 21
    path.write_text(f"{2**32 - 1}\n")  # the last value: valid, and used up
    with pytest.raises(FrameError, match="exhausted"):
        FileCounter(path).next()


@pytest.mark.parametrize(("content", "problem"), [
    (b"abc", r"holds 'abc', not an integer 0\.\.4294967295"),
    (b"99999999999", r"counter 99999999999 is beyond the u32 range"),
    (b"-5", r"holds '-5', not an integer"),
    (b"12 13", r"holds '12 13', not an integer"),
    (b"", r"the counter file is empty"),
    (b"\xff\xfe7", r"holds '\\xff\\xfe7', not an integer"),
])
def test_a_bad_counter_file_is_a_one_line_error_naming_it(tmp_path, content: bytes,
                                                          problem: str) -> None:
    path = tmp_path / "rx.counter"
    path.write_bytes(content)
    with pytest.raises(CounterFileError, match=problem) as exc:
        FileCounter(path)
    message = str(exc.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    # The project's error: the command line turns it into exit status 2.
    assert isinstance(exc.value, DynslamError)


def test_counter_file_writes_are_atomic(tmp_path, monkeypatch) -> None:
    path = tmp_path / "tx.counter"
    c = FileCounter(path, reserve=4)
    assert [c.next() for _ in range(4)] == [1, 2, 3, 4] and path.read_text() == "4\n"
    seen: list[tuple[str, str]] = []
    replace = os.replace

    def spy(src, dst):
        # The new value is complete in a temporary file of the same folder before the rename.
        assert os.path.dirname(src) == str(tmp_path) and open(src).read() == "8\n"
        assert path.read_text() == "4\n"
        seen.append((os.path.basename(src), os.path.basename(dst)))
        replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    assert c.next() == 5 and path.read_text() == "8\n" and len(seen) == 1
    monkeypatch.setattr(os, "replace", replace)

    def broken(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken)
    for _ in range(3):
        c.next()  # 6, 7, 8 were reserved already: no write
    with pytest.raises(CounterFileError, match=r"tx.counter: cannot write the counter file: No "
                       r"space left on device"):
        c.next()  # 9 is not on disk: not handed out
    monkeypatch.setattr(os, "replace", replace)
    assert path.read_text() == "8\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tx.counter"]
    assert c.next() == 10 and path.read_text() == "13\n"


# ---------------------------------------------------------------------------------------------
# Airtime and duty cycle

TABLE = {  # payload bytes -> ms for SF7..SF12, BW 125 kHz, CR 4/5, preamble 8, CRC on
    16: [51.5, 92.7, 165, 330, 660, 1319],
    24: [61.7, 113, 206, 371, 823, 1483],
    58: [113, 195, 370, 657, 1397, 2630],
}


@pytest.mark.parametrize("payload", sorted(TABLE))
@pytest.mark.parametrize("sf", range(7, 13))
def test_airtime_matches_the_table(payload: int, sf: int) -> None:
    want = TABLE[payload][sf - 7] / 1e3
    assert lora_airtime_s(payload, sf) == pytest.approx(want, rel=0.01)


def test_airtime_arguments() -> None:
    assert lora_airtime_s(24, 7, 250_000) == pytest.approx(lora_airtime_s(24, 7) / 2, rel=0.01)
    assert lora_airtime_s(24, 7, cr=8) > lora_airtime_s(24, 7)
    with pytest.raises(ValueError, match="sf"):
        lora_airtime_s(24, 13)


def test_duty_cycle_budget_refuses_and_recovers() -> None:
    now = [0.0]
    b = DutyCycleBudget(0.10, window_s=10.0, clock=lambda: now[0])  # 1 s on air per 10 s
    air = 0.1
    for i in range(10):
        now[0] = i * 0.2
        b.charge(air)
    now[0] = 2.0
    assert b.used_s() == pytest.approx(1.0)
    assert not b.can_send(air)
    with pytest.raises(DutyCycleExceeded, match=r"exceed the budget of 10.0% of 10 s") as exc:
        b.charge(air)
    assert exc.value.retry_after_s == pytest.approx(8.0, abs=0.01)
    assert b.refusals == 1 and b.total_s == pytest.approx(1.0)
    now[0] = 9.9  # a 0.1 s transmission would end at 10.0: the window [0, 10] is full
    assert not b.can_send(air)
    now[0] = 10.05  # the first transmission [0, 0.1] is half out of the window
    assert b.used_s() == pytest.approx(0.95)
    assert b.can_send(air)  # it would end at 10.15: [0, 0.1] is out of [0.15, 10.15]
    b.charge(air)
    now[0] = 10.15
    assert b.fraction_used() == pytest.approx(0.1)
    assert issubclass(DutyCycleExceeded, DynslamError)


# ---------------------------------------------------------------------------------------------
# Keys


def test_key_from_env_and_file(tmp_path) -> None:
    key = os.urandom(32)
    assert load_key(environ={"DYNSLAM_LORA_KEY": key.hex()}) == key
    path = tmp_path / "lora.key"
    write_key_file(path, key)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_key(path) == key
    assert load_key(environ={"DYNSLAM_LORA_KEY_FILE": str(path)}) == key


def test_key_errors_are_clear(tmp_path) -> None:
    with pytest.raises(KeyFileError, match=r"no LoRa link key: .*DYNSLAM_LORA_KEY"):
        load_key(environ={})
    with pytest.raises(KeyFileError, match=r"\$DYNSLAM_LORA_KEY: key of 4 bytes"):
        load_key(environ={"DYNSLAM_LORA_KEY": "00112233"})
    with pytest.raises(KeyFileError, match="hex digits"):
        load_key(environ={"DYNSLAM_LORA_KEY": "not hex"})
    with pytest.raises(KeyFileError, match="not found"):
        load_key(tmp_path / "missing")
    path = tmp_path / "open.key"
    path.write_text(os.urandom(32).hex())
    path.chmod(0o644)
    with pytest.raises(KeyFileError, match="readable by every user"):
        load_key(path)
    with pytest.warns(UserWarning, match="group"):
        assert len(load_key(path, allow_insecure=True)) == 32
    path.chmod(0o640)
    with pytest.warns(UserWarning, match="group"):
        load_key(path)


# ---------------------------------------------------------------------------------------------
# The decoder under fuzzing (the big run: benches/fuzz_lora.py)


def frame_inputs() -> st.SearchStrategy[bytes]:
    """Random bytes, random frames with a valid CRC, authentic frames with random payloads (of
    the type's size or any), frames signed with another key, and valid frames cut, extended or
    with bytes changed."""
    valid = st.sampled_from([encode_frame(m, 1 + i, KEY) for i, m in enumerate(MESSAGES)])
    raw_crc = st.binary(max_size=60).map(_reframe)

    @st.composite
    def authentic(draw: st.DrawFn) -> bytes:
        t = draw(st.sampled_from(sorted(fr.message_types())))
        lo, hi = fr._SIZES[t]
        payload = draw(st.one_of(st.binary(min_size=lo, max_size=hi), st.binary(max_size=42)))
        body = fr._HEADER.pack(draw(st.sampled_from([1, 1, 1, 0, 2])), t,
                               draw(st.integers(0, 2**32 - 1))) + payload
        return _reframe(body + fr._tag(KEY, body))

    @st.composite
    def other_key(draw: st.DrawFn) -> bytes:
        msg = draw(st.sampled_from(MESSAGES))
        return encode_frame(msg, draw(st.integers(1, 2**32 - 1)), draw(st.binary(min_size=16,
                                                                                 max_size=32)))

    @st.composite
    def mutated(draw: st.DrawFn) -> bytes:
        data = bytearray(draw(valid))
        for _ in range(draw(st.integers(1, 4))):
            op = draw(st.sampled_from(["flip", "cut", "insert", "set"]))
            i = draw(st.integers(0, max(len(data) - 1, 0)))
            if op == "flip" and data:
                data[i] ^= 1 << draw(st.integers(0, 7))
            elif op == "cut":
                del data[i:]
            elif op == "insert":
                data[i:i] = draw(st.binary(min_size=1, max_size=4))
            elif data:
                data[i] = draw(st.integers(0, 255))
        return bytes(data)

    return st.one_of(st.binary(max_size=80), raw_crc, authentic(), authentic(), other_key(),
                     mutated())


def check_decoder(data: bytes) -> None:
    """What the fuzzer asserts: only FrameError escapes, and accepted frames re-encode."""
    for chunk in Deframer().feed(data + b"\x00"):
        if isinstance(chunk, FrameError):
            continue
        try:
            frame = decode_frame(chunk, KEY)
        except FrameError as exc:
            assert exc.reason in {"cobs", "length", "crc", "version", "type", "direction", "mac",
                                  "payload"}
            continue
        # Accepted: the message re-encodes to a frame that decodes to the same message.
        again = decode_frame(encode_frame(frame.message, frame.counter, KEY), KEY)
        assert again.message == frame.message


@given(frame_inputs())
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          database=None)
def test_fuzz_decoder_raises_only_frame_error(data: bytes) -> None:
    check_decoder(data)
