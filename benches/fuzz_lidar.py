"""Fuzz the LD-OEM telegram parser: frame decoder and profile payload parser, with hypothesis.

    python benches/fuzz_lidar.py [--examples N] [--seed S]

Inputs are random bytes, valid profile frames of random formats (every defined format bit
combination, 0..3 sectors, 0..40 points) mutated (bytes flipped, inserted, deleted, the
stream cut short, the length field overwritten, garbage around), and frames with a correct
checksum around random ``83 01`` payloads, fed to :class:`FrameDecoder` in random pieces.
Checked on every input: nothing raises but :class:`LidarProtocolError` (from the strict
functions; the decoder never raises); every input byte is accounted for (garbage, a good
frame, or still buffered); each frame the decoder returns re-decodes strictly; each parsed
profile is self-consistent; an unmutated profile parses back to what was encoded.

tests/test_lidar_protocol.py runs the same check on a few hundred examples.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

import numpy as np
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from dynslam.devices.lidar import protocol as P
from dynslam.devices.lidar.protocol import FrameDecoder, LidarProtocolError, decode_frame, parse_profile

DEFINED_BITS = 0x3FFF
COUNT = {"examples": 0, "frames": 0, "profiles": 0, "rejected": 0}


@st.composite
def _profile(draw):
    fmt = draw(st.integers(0, DEFINED_BITS)) | draw(st.sampled_from([0, P.FORMAT_RANGE, P.FORMAT_RANGE_ECHO]))
    nsec = draw(st.integers(0, 3))
    sectors = []
    for _ in range(nsec):
        n = draw(st.integers(0, 40))
        # One block of bytes per sector (hypothesis draws are the fuzz's cost): 7 header words,
        # then distances, directions, echoes.
        raw = np.frombuffer(draw(st.binary(min_size=14 + 6 * n, max_size=14 + 6 * n)), dtype=">u2")
        h = [int(v) for v in raw[:7]]
        sectors.append(
            {
                "number": h[0] & 7,
                "step_ticks": h[1] & 63,
                "t_start_ms": h[2],
                "start_ticks": h[3] % 5760,
                "t_end_ms": h[4],
                "end_ticks": h[5] % 5760,
                "distances": raw[7 : 7 + n].astype(np.uint16),
                "directions": raw[7 + n : 7 + 2 * n].astype(np.uint16),
                "echoes": raw[7 + 2 * n :].astype(np.uint16),
            }
        )
    status = draw(st.integers(0, 255))
    count = draw(st.integers(0, 0xFFFF))
    payload = P.encode_profile(sectors, format=fmt, profile_sent=1, profile_count=count, status=status)
    return fmt, sectors, status, count, payload


@st.composite
def _mutated(draw):
    fmt, sectors, status, count, payload = draw(_profile())
    frame = bytearray(P.encode_frame(payload))
    n_mut = draw(st.integers(0, 4))
    for _ in range(n_mut):
        op = draw(st.sampled_from(["flip", "insert", "delete", "truncate", "length", "dup"]))
        if not frame:
            break
        i = draw(st.integers(0, len(frame) - 1))
        if op == "flip":
            frame[i] ^= draw(st.integers(1, 255))
        elif op == "insert":
            frame[i:i] = draw(st.binary(min_size=1, max_size=12))
        elif op == "delete":
            del frame[i : i + draw(st.integers(1, 12))]
        elif op == "truncate":
            del frame[i:]
        elif op == "length" and len(frame) >= 8:
            frame[4:8] = draw(st.integers(0, 2**32 - 1)).to_bytes(4, "big")
        elif op == "dup":
            frame += frame[: i + 1]
    prefix = draw(st.binary(max_size=16))
    suffix = draw(st.binary(max_size=16))
    original = (fmt, sectors, status, count, payload) if n_mut == 0 else None
    return prefix + bytes(frame) + suffix, original


@st.composite
def _random_profile_frame(draw):
    body = draw(st.binary(max_size=200))
    head = b"\x83\x01" + draw(st.integers(0, 0xFFFF)).to_bytes(2, "big") + draw(st.integers(0, 9)).to_bytes(2, "big")
    return P.encode_frame(head + body), None


@st.composite
def fuzz_inputs(draw):
    """(stream bytes, cut points, original profile or None)."""
    data, original = draw(
        st.one_of(
            st.binary(max_size=300).map(lambda b: (b, None)),
            _mutated(),
            _random_profile_frame(),
            st.lists(_mutated(), min_size=2, max_size=4).map(
                lambda xs: (b"".join(x[0] for x in xs), None)
            ),
        )
    )
    cuts = sorted(draw(st.lists(st.integers(0, max(len(data), 1)), max_size=6)))
    return data, cuts, original


def _check_profile(prof: P.Profile) -> None:
    a, r = prof.angles, prof.ranges
    assert a.shape == r.shape == (prof.points,)
    assert len(prof.sectors) <= P.MAX_SECTORS
    ok = ~np.isnan(r)
    assert (r[ok] > 0).all() and (r[ok] < 256).all()
    assert np.isfinite(a).all()


def fuzz_one(case) -> None:
    """One fuzz input through every parser entry point; raises AssertionError on a bug."""
    data, cuts, original = case
    COUNT["examples"] += 1
    dec = FrameDecoder()
    frames = []
    last = 0
    for c in [*cuts, len(data)]:
        frames += dec.feed(data[last:c])
        last = c
    assert len(data) == dec.garbage_bytes + sum(P.FRAME_OVERHEAD + len(f.payload) for f in frames) + dec.buffered
    dec.discard_partial()
    assert not dec.in_frame
    for f in frames:
        COUNT["frames"] += 1
        raw = data[f.offset : f.offset + P.FRAME_OVERHEAD + len(f.payload)]
        assert decode_frame(raw).payload == f.payload
        try:
            prof = parse_profile(f.payload)
        except LidarProtocolError:
            COUNT["rejected"] += 1
            continue
        COUNT["profiles"] += 1
        _check_profile(prof)
    for blob in (data, data[8:-1], data[8:]):
        try:
            decode_frame(blob)
        except LidarProtocolError:
            pass
        try:
            _check_profile(parse_profile(blob))
        except LidarProtocolError:
            pass
    if original is not None:
        fmt, sectors, status, count, payload = original
        assert len(frames) == 1 and frames[0].payload == payload
        prof = parse_profile(payload)
        assert prof.format == fmt and len(prof.sectors) == len(sectors)
        if fmt & P.PROFILECOUNT:
            assert prof.profile_count == count
        if fmt & P.SENSTAT:
            assert prof.sensor_mode == status & 0x0F and prof.motor_mode == status >> 4
        for got, want in zip(prof.sectors, sectors):
            n = want["distances"].size if fmt & P.POINTNUM else 0
            assert len(got) == n
            if n and fmt & P.DISTANCE:
                np.testing.assert_array_equal(got.distances, want["distances"])
            if n and fmt & P.ECHO:
                np.testing.assert_array_equal(got.echoes, want["echoes"])
            if fmt & P.TSTART:
                assert got.t_start_ms == want["t_start_ms"]


def run(examples: int, seed_value: int | None = None) -> tuple[int, float]:
    """Runs ``examples`` hypothesis examples; returns (examples run, seconds)."""
    COUNT.update(examples=0, frames=0, profiles=0, rejected=0)

    @settings(max_examples=examples, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(fuzz_inputs())
    def target(case) -> None:
        fuzz_one(case)

    if seed_value is not None:
        target = seed(seed_value)(target)
    t0 = time.perf_counter()
    target()
    return COUNT["examples"], time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", type=int, default=100_000, help="hypothesis examples (default 100000)")
    ap.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: random)")
    args = ap.parse_args(argv)
    # The decoder logs every dropped frame; the fuzz makes millions.
    logging.getLogger("dynslam.devices.lidar").setLevel(logging.CRITICAL)
    n, secs = run(args.examples, args.seed)
    print(
        f"fuzz_lidar: {n} examples in {secs:.1f} s ({n / secs:.0f}/s), no exception other than "
        f"LidarProtocolError; {COUNT['frames']} frames decoded, {COUNT['profiles']} profiles parsed, "
        f"{COUNT['rejected']} frame payloads rejected by parse_profile"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
