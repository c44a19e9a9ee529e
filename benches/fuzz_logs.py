"""Fuzz the log readers: CARMEN text logs (plain and gzip) and dynslam ``.npz`` recordings, with
hypothesis.

    python benches/fuzz_logs.py [--examples N] [--seed S]

Inputs, each written to a file and read through :func:`dynslam.io.datasets.open_dataset`:

- CARMEN logs: lines of every kind the reader knows (FLASER, ROBOTLASER1, RAWLASER1, ODOM) and
  of kinds it skips, well formed, then mutated (a field replaced by a hostile one: NaN, 1e300,
  huge or negative counts, non-UTF-8 bytes, NUL, digit separators, a field of thousands of
  characters; fields dropped or repeated; a field repeated up to 400,000 times, which makes a
  line beyond the 1 MiB limit), random bytes, and CRLF line ends;
- the same logs gzip-compressed, whole or cut short or with bytes flipped, and gzip bombs (a few
  KB that expand to megabytes without a line end);
- recordings: valid ones of 0..4 scans with keys removed or replaced by arrays of another kind,
  shape or length, ``.npy`` headers that declare huge shapes, archives with bytes flipped or cut
  short, and files that are not archives at all.

Checked on every input: reading raises nothing but :class:`LogFormatError`; every scan yielded
has at most ``max_beams`` beams, ranges and angles of one length, a stamp within ``MAX_STAMP``
and later than the previous one, and the next index. At the end: the peak RSS of the process
is under 200 MB. Printed: inputs by kind, exceptions by type, scans read, peak RSS.
"""

from __future__ import annotations

import argparse
import gzip
import io
import resource
import sys
import tempfile
import time
import warnings
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from dynslam.errors import LogFormatError
from dynslam.io.datasets import MAX_STAMP, open_dataset

#: Peak RSS the readers must stay under, in MB.
RSS_LIMIT_MB = 200
COUNT: Counter[str] = Counter()
RAISED: Counter[str] = Counter()

# Field values that have broken parsers: not numbers, not finite, out of range, not text.
HOSTILE = [
    b"nan", b"NaN", b"inf", b"-inf", b"1e300", b"-1e300", b"1e400", b"-1", b"0", b"-0", b"1.5",
    b"99999999999999999999999", b"1_000", b"0x1A", b"1e", b"+", b"-", b".", b"", b"abc",
    b"\xff\xfe", b"\x00", b"1\x002", b"\xc3\x28", b"9" * 5000, b"1.0" * 700, b"#", b"FLASER",
]  # fmt: skip


# Strategies return small recipes, rendered to bytes by :func:`render` outside hypothesis:
# hypothesis keeps recent examples, and megabyte lines kept by the thousand would be the RSS
# measured. Numbers come from a numpy generator seeded by one draw (cheap, reproducible).


def _numbers(rng: np.random.Generator, n: int) -> list[bytes]:
    return [repr(v).encode() for v in rng.uniform(-100.0, 100.0, n).tolist()]


# Strategies built once: building them inside every draw costs more than the draws.
_SEEDS = st.integers(0, 2**32 - 1)
_KINDS = st.sampled_from(["FLASER", "ROBOTLASER1", "RAWLASER1", "ODOM", "PARAM", "#", "SYNC"])
_BEAMS = st.integers(0, 40)
_REMISSIONS = st.integers(0, 3)
_STEPS = st.floats(-0.1, 0.1)
_STAMPS = st.floats(0, 1e4)
_MUTATIONS = st.integers(0, 3)
_OPS = st.sampled_from(["hostile", "drop", "dup", "repeat"])
_HOSTILE = st.sampled_from(HOSTILE)
_TIMES = st.sampled_from([2, 100, 20_000, 400_000])
_SEPARATORS = st.sampled_from([b" ", b"\t", b"  "])


@st.composite
def _line(draw) -> tuple[list[bytes], tuple[int, int] | None, bytes]:
    """(fields, (field to repeat, times) or None, separator)."""
    rng = np.random.default_rng(draw(_SEEDS))
    kind = draw(_KINDS)
    n = draw(_BEAMS)
    if kind == "FLASER":
        tokens = [b"FLASER", str(n).encode(), *_numbers(rng, n + 7), b"host", b"1.0"]
    elif kind in ("ROBOTLASER1", "RAWLASER1"):
        k = draw(_REMISSIONS)
        step = repr(draw(_STEPS)).encode()
        stamp = repr(draw(_STAMPS)).encode()
        tokens = [kind.encode(), b"0", *_numbers(rng, 2), step, b"30", b"0.01", b"0", str(n).encode(),
                  *_numbers(rng, n), str(k).encode(), *_numbers(rng, k),
                  *(_numbers(rng, 11) if kind == "ROBOTLASER1" else []), stamp, b"host", stamp]  # fmt: skip
    else:
        tokens = [kind.encode(), *_numbers(rng, n % 10), b"host", b"1.0"]
    repeat = None
    for _ in range(draw(_MUTATIONS)):
        if not tokens:
            break
        i = draw(st.integers(0, len(tokens) - 1))
        op = draw(_OPS)
        if op == "hostile":
            tokens[i] = draw(_HOSTILE)
        elif op == "drop":
            del tokens[i]
        elif op == "dup":
            tokens.insert(i, tokens[i])
        else:
            repeat = (i, draw(_TIMES))
    return tokens, repeat, draw(_SEPARATORS)


def _render_line(recipe: tuple[list[bytes], tuple[int, int] | None, bytes] | bytes) -> bytes:
    if isinstance(recipe, bytes):
        return recipe
    tokens, repeat, separator = recipe
    if repeat is not None and repeat[0] < len(tokens):
        i, times = repeat
        # Up to 2 MB of line: twice the default max_line_bytes.
        times = min(times, 2_000_000 // (len(tokens[i]) + 1))
        tokens = tokens[:i] + [tokens[i]] * times + tokens[i + 1 :]
    return separator.join(tokens)


_LINES = st.lists(st.one_of(_line(), st.binary(max_size=80)), max_size=6)
_ENDS = st.sampled_from([b"\n", b"\r\n"])


@st.composite
def carmen_text(draw) -> tuple:
    """A recipe: (lines, line end, whether the last line ends)."""
    return draw(_LINES), draw(_ENDS), draw(st.booleans())


def _render_text(recipe: tuple) -> bytes:
    lines, end, final = recipe
    return end.join(_render_line(line) for line in lines) + (end if final else b"")


# Gzip bombs: megabytes of fields and no line end, from a few KB (made once: compressing
# megabytes for every example would be most of the run).
_BOMBS = [
    gzip.compress(b"FLASER %d " % n + b"1.0 " * n, 9, mtime=0) for n in (300_000, 1_500_000)
] + [gzip.compress(b"\x00" * 8_000_000, 9, mtime=0)]


_GZIP_KINDS = st.sampled_from(["whole", "cut", "flipped", "bomb"])
_FLIPS = st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=4)
_FRACTIONS = st.floats(0, 1)


@st.composite
def carmen_gzip(draw) -> tuple:
    """A recipe: ("bomb", index) or (kind, text recipe, [(place in 0..1, xor)], cut in 0..1)."""
    kind = draw(_GZIP_KINDS)
    if kind == "bomb":
        return "bomb", draw(st.integers(0, len(_BOMBS) - 1))
    return kind, draw(carmen_text()), draw(_FLIPS), draw(_FRACTIONS)


def _render_gzip(recipe: tuple) -> bytes:
    if recipe[0] == "bomb":
        return _BOMBS[recipe[1]]
    kind, text, flips, cut = recipe
    data = bytearray(gzip.compress(_render_text(text), mtime=0))
    if kind == "cut":
        del data[int(cut * len(data)) :]
    elif kind == "flipped":
        for place, xor in flips:
            data[int(place * len(data))] ^= xor
    return bytes(data)


def _recording_arrays(n_scans: int, sizes: list[int], stamps: list[float]) -> dict[str, np.ndarray]:
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    m = int(offsets[-1])
    return {
        "format": np.array("dynslam-recording/1"),
        "offsets": offsets,
        "ranges": np.linspace(0.5, 9.0, m),
        "angles": np.linspace(-1.5, 1.5, m),
        "stamps": np.array(sorted(stamps), dtype=np.float64),
        "range_min": np.zeros(n_scans),
        "range_max": np.full(n_scans, 10.0),
        "poses": np.zeros((n_scans, 3)),
        "has_pose": np.ones(n_scans, dtype=bool),
        "odometry": np.zeros((n_scans, 3)),
        "has_odometry": np.zeros(n_scans, dtype=bool),
        "origins": np.array([f"s{i}" for i in range(n_scans)]),
    }


_ODD_ARRAYS = [
    np.zeros(0), np.zeros((2, 2)), np.array([0, 5, 3]), np.array([1.0, np.nan]), np.array(["x"]),
    np.array(1e300), np.array([True]), np.zeros(7, dtype=np.int8), np.array([0, 2**62]),
    np.array([0, 1, 2], dtype=np.uint64), np.array([-1e300, 1e300]), np.zeros(3, dtype=">f8"),
]  # fmt: skip


def _with_shape(npy: bytes, shape: tuple[int, ...]) -> bytes:
    """The ``.npy`` file ``npy`` with a header that declares ``shape`` (the data unchanged)."""
    stream = io.BytesIO(npy)
    version = np.lib.format.read_magic(stream)
    _shape, fortran, dtype = (
        np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    )(stream)
    out = io.BytesIO()
    header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": fortran, "shape": shape}
    np.lib.format.write_array_header_2_0(out, header)
    return out.getvalue() + npy[stream.tell() :]


_SCAN_COUNTS = st.integers(0, 4)
_SIZES = st.integers(0, 30)
_RECORDING_STAMPS = st.floats(-1e3, 1e3)
_EDITS = st.integers(0, 2)
_KEYS = st.sampled_from(sorted(_recording_arrays(1, [1], [0.0])))
_ODD = st.sampled_from(_ODD_ARRAYS)
_RECORDING_KINDS = st.sampled_from(["whole", "whole", "flipped", "cut", "header", "garbage"])
_HUGE = st.sampled_from([10**9, 2**40, 2**62, 10**30])


@st.composite
def recording(draw) -> bytes:
    """The bytes of a recording (a few KB at most: small enough for hypothesis to keep)."""
    n = draw(_SCAN_COUNTS)
    sizes = draw(st.lists(_SIZES, min_size=n, max_size=n))
    stamps = draw(st.lists(_RECORDING_STAMPS, min_size=n, max_size=n))
    arrays = _recording_arrays(n, sizes, stamps)
    for _ in range(draw(_EDITS)):
        key = draw(_KEYS)
        if draw(st.booleans()):
            arrays.pop(key, None)
        else:
            arrays[key] = draw(_ODD)
    buffer = io.BytesIO()
    (np.savez_compressed if draw(st.booleans()) else np.savez)(buffer, **arrays)
    data = bytearray(buffer.getvalue())
    kind = draw(_RECORDING_KINDS)
    if kind == "flipped":
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] ^= draw(st.integers(1, 255))
    elif kind == "cut":
        del data[draw(st.integers(0, len(data))) :]
    elif kind == "header":
        # An uncompressed member whose .npy header declares a shape the data cannot fill.
        with zipfile.ZipFile(io.BytesIO(bytes(data))) as archive:
            members = {name: archive.read(name) for name in archive.namelist()}
        if members:
            name = draw(st.sampled_from(sorted(members)))
            members[name] = _with_shape(members[name], (draw(_HUGE), *draw(st.lists(_SIZES, max_size=1))))
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w") as archive:
            for member, content in members.items():
                archive.writestr(member, content)
        data = bytearray(out.getvalue())
    elif kind == "garbage":
        data = bytearray(b"PK\x03\x04" + draw(st.binary(max_size=200)))
    return bytes(data)


@st.composite
def fuzz_inputs(draw) -> tuple[str, object]:
    """(file suffix, recipe of its content)."""
    return draw(
        st.one_of(
            carmen_text().map(lambda r: (".log", r)),
            carmen_gzip().map(lambda r: (".log.gz", r)),
            recording().map(lambda r: (".npz", r)),
        )
    )


def render(case: tuple[str, object]) -> bytes:
    """The bytes of the file an input describes."""
    suffix, recipe = case
    if suffix == ".log":
        return _render_text(recipe)  # type: ignore[arg-type]
    if suffix == ".log.gz":
        return _render_gzip(recipe)  # type: ignore[arg-type]
    return recipe  # type: ignore[return-value]


def fuzz_one(folder: Path, case: tuple[str, object]) -> None:
    """One input through its reader; raises AssertionError on a bug."""
    suffix = case[0]
    content = render(case)
    COUNT["inputs"] += 1
    COUNT[f"inputs {suffix}"] += 1
    path = folder / f"input{suffix}"
    path.write_bytes(content)
    dataset = open_dataset(path)
    last = -np.inf
    try:
        for k, scan in enumerate(dataset):
            COUNT["scans"] += 1
            assert scan.index == k
            assert len(scan) <= dataset.limits.max_beams
            assert scan.ranges.shape == scan.angles.shape == (len(scan),)
            assert abs(scan.stamp) <= MAX_STAMP and scan.stamp > last
            last = scan.stamp
    except LogFormatError:
        RAISED["LogFormatError"] += 1
    except Exception as error:
        RAISED[type(error).__name__] += 1
        raise AssertionError(f"{suffix} input raised {type(error).__name__}: {error}") from error


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, in MB (Linux reports KB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run(examples: int, seed_value: int | None = None, chunk: int = 1000) -> float:
    """Runs ``examples`` hypothesis examples, ``chunk`` to a hypothesis run; returns the seconds
    taken.

    Hypothesis remembers every example of a run (to explore new ones), so one run of 100,000
    would be hundreds of MB of hypothesis, not of the readers; runs of ``chunk`` examples, each
    seeded anew, keep the peak RSS a measure of the readers.
    """
    COUNT.clear()
    RAISED.clear()
    # Memory-backed when the machine has it: the run writes one small file per input.
    shm = Path("/dev/shm")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=shm if shm.is_dir() else None) as tmp:
        folder = Path(tmp)
        for k, start in enumerate(range(0, examples, chunk)):

            @settings(
                max_examples=min(chunk, examples - start),
                deadline=None,
                database=None,
                suppress_health_check=list(HealthCheck),
            )
            @given(fuzz_inputs())
            def target(case: tuple[str, object]) -> None:
                fuzz_one(folder, case)

            if seed_value is not None:
                target = seed(seed_value * 1_000_003 + k)(target)
            with warnings.catch_warnings():
                # Stamps out of order are warned about once a pass; the fuzz makes thousands.
                warnings.simplefilter("ignore", RuntimeWarning)
                target()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", type=int, default=100_000, help="hypothesis examples (default 100000)")
    ap.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: random)")
    args = ap.parse_args(argv)
    secs = run(args.examples, args.seed)
    n = COUNT["inputs"]
    rss = peak_rss_mb()
    kinds = ", ".join(f"{COUNT[f'inputs {s}']} {s}" for s in (".log", ".log.gz", ".npz"))
    raised = ", ".join(f"{name} {count}" for name, count in RAISED.most_common()) or "none"
    print(
        f"fuzz_logs: {n} inputs ({kinds}) in {secs:.1f} s ({n / secs:.0f}/s); exceptions by type: "
        f"{raised}; {COUNT['scans']} scans read; peak RSS {rss:.0f} MB (limit {RSS_LIMIT_MB} MB)"
    )
    if rss >= RSS_LIMIT_MB:
        print(f"fuzz_logs: FAILED: peak RSS {rss:.0f} MB is not under {RSS_LIMIT_MB} MB", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
