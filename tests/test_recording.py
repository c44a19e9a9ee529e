"""dynslam's .npz recordings: exact round trips and errors that name the key."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.datasets import (
    FORMAT_TAG,
    MAX_STAMP,
    CarmenDataset,
    RecordingDataset,
    Scan,
    open_dataset,
    write_recording,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared(name: str) -> Path:
    """A file of the shared real data; the test is skipped when the data is absent."""
    path = DATA / name
    if not path.exists():
        pytest.skip(f"shared data file {path} is absent")
    return path


def bits(a: np.ndarray | None) -> bytes | None:
    """The bytes of a float64 array, so NaN payloads and signed zeros compare too."""
    return None if a is None else np.ascontiguousarray(a, dtype=np.float64).tobytes()


def assert_identical(written: list[Scan], read: list[Scan], path: Path) -> None:
    assert len(read) == len(written)
    for i, (a, b) in enumerate(zip(written, read)):
        assert b.index == i
        assert bits(b.ranges) == bits(a.ranges)
        assert bits(b.angles) == bits(a.angles)
        assert bits(np.array([b.stamp, b.range_min, b.range_max])) == bits(
            np.array([a.stamp, a.range_min, a.range_max])
        )
        assert bits(b.pose) == bits(a.pose)
        assert bits(b.odometry) == bits(a.odometry)
        assert b.origin == (a.origin or f"{path}[{i}]")


any_float = st.floats(allow_nan=True, allow_infinity=True)
# Stamps the reader takes (finite, within MAX_STAMP); the test sorts them into time order.
stamp_float = st.floats(min_value=-MAX_STAMP, max_value=MAX_STAMP)


@st.composite
def scans(draw: st.DrawFn) -> Scan:
    n = draw(st.integers(min_value=0, max_value=30))
    pose = st.none() | st.lists(any_float, min_size=3, max_size=3)
    return Scan(
        ranges=draw(st.lists(any_float, min_size=n, max_size=n)),
        angles=draw(st.lists(any_float, min_size=n, max_size=n)),
        stamp=draw(stamp_float),
        range_min=draw(any_float),
        range_max=draw(any_float),
        pose=draw(pose),
        odometry=draw(pose),
        origin=draw(st.text(alphabet=st.characters(blacklist_characters="\0"), max_size=12)),
    )


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(written=st.lists(scans(), max_size=6, unique_by=lambda s: s.stamp))
def test_recording_round_trips_exactly(tmp_path: Path, written: list[Scan]) -> None:
    # In time order: the reader drops a scan stamped at or before the one it yielded last.
    for scan, stamp in zip(written, sorted(s.stamp for s in written)):
        scan.stamp = stamp
    path = tmp_path / "prop.npz"
    assert write_recording(path, written) == len(written)
    assert_identical(written, list(RecordingDataset(path)), path)


def test_recording_keeps_nan_and_none(tmp_path: Path) -> None:
    written = [
        Scan(ranges=[1.0, math.nan, math.inf], angles=[-1.0, 0.0, 1.0], stamp=2.5, pose=[1, 2, 3]),
        Scan(ranges=[], angles=[], stamp=3.0, odometry=[4, 5, 6]),
    ]
    path = tmp_path / "r.npz"
    write_recording(path, written)
    first, second = RecordingDataset(path)
    assert np.isnan(first.ranges[1]) and first.ranges[2] == math.inf
    assert first.odometry is None and second.pose is None
    assert second.odometry.tolist() == [4.0, 5.0, 6.0]
    assert len(second) == 0
    assert not (tmp_path / "r.npz.npz").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]


def test_recording_of_fr079_is_identical(tmp_path: Path) -> None:
    source = CarmenDataset(shared("fr079-corrected.log.gz"))
    path = tmp_path / "fr079.npz"
    # The writer takes the dataset itself (any iterable of scans).
    assert write_recording(path, source) == 4791
    ds = open_dataset(path)
    assert isinstance(ds, RecordingDataset)
    assert ds.name == "fr079"
    read = list(ds)
    assert_identical(list(source), read, path)
    assert ds.stats.scans == 4791
    assert ds.stats.beams == 4791 * 360
    assert ds.stats.invalid_returns == 36004
    # The origins still point into the CARMEN log.
    assert read[0].origin.endswith("fr079-corrected.log.gz:192")


def test_use_poses_false(tmp_path: Path) -> None:
    path = tmp_path / "r.npz"
    write_recording(path, [Scan(ranges=[1.0], angles=[0.0], stamp=0.0, pose=[1, 2, 3])])
    (scan,) = RecordingDataset(path, use_poses=False)
    assert scan.pose is None


def test_origin_with_nul_is_rejected(tmp_path: Path) -> None:
    scan = Scan(ranges=[1.0], angles=[0.0], stamp=0.0, origin="a\0")
    with pytest.raises(DynslamError, match="NUL"):
        write_recording(tmp_path / "r.npz", [scan])
    assert list(tmp_path.iterdir()) == []


# --- damaged recordings ------------------------------------------------------------------------


@pytest.fixture
def arrays(tmp_path: Path) -> dict[str, np.ndarray]:
    """The arrays of a valid two-scan recording with origins."""
    path = tmp_path / "good.npz"
    write_recording(
        path,
        [
            Scan(ranges=[1.0, 2.0], angles=[0.0, 0.1], stamp=1.0, origin="x:1"),
            Scan(ranges=[3.0], angles=[0.0], stamp=2.0, pose=[1, 2, 3]),
        ],
    )
    with np.load(path) as npz:
        return {key: npz[key] for key in npz.files}


def read_modified(tmp_path: Path, arrays: dict[str, np.ndarray]) -> list[Scan]:
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return list(RecordingDataset(path))


@pytest.mark.parametrize(
    "key",
    [
        "format", "offsets", "ranges", "angles", "stamps", "range_min", "range_max",
        "poses", "has_pose", "odometry", "has_odometry",
    ],
)  # fmt: skip
def test_missing_key_is_named(tmp_path: Path, arrays: dict[str, np.ndarray], key: str) -> None:
    del arrays[key]
    with pytest.raises(LogFormatError, match=rf"bad\.npz: key '{key}': missing"):
        read_modified(tmp_path, arrays)


def test_origins_are_optional(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    del arrays["origins"]
    scans = read_modified(tmp_path, arrays)
    assert [s.origin for s in scans] == [f"{tmp_path / 'bad.npz'}[0]", f"{tmp_path / 'bad.npz'}[1]"]


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("format", np.array("dynslam-recording/2"), "expected 'dynslam-recording/1', found"),
        ("format", np.array([FORMAT_TAG]), "expected 'dynslam-recording/1', found <U19 (1,)"),
        ("poses", np.zeros((2, 2)), "expected kind 'f' shape (2, 3), found float64 (2, 2)"),
        ("has_pose", np.zeros(2), "expected kind 'b' shape (2,), found float64"),
        ("ranges", np.zeros(2), "expected kind 'f' shape (3,), found float64 (2,)"),
        ("stamps", np.zeros(2, dtype=np.int64), "expected kind 'f' shape (2,), found int64"),
        ("origins", np.array(["a"]), "expected kind 'U' shape (2,)"),
        ("offsets", np.array([0, 3, 2]), "must start at 0 and never decrease"),
        ("offsets", np.array([1, 2, 3]), "must start at 0 and never decrease"),
        ("offsets", np.array([0.0, 2.0, 3.0]), "expected 1-D integers, found float64"),
    ],
)
def test_bad_key_is_named(
    tmp_path: Path, arrays: dict[str, np.ndarray], key: str, value: np.ndarray, message: str
) -> None:
    arrays[key] = value
    with pytest.raises(LogFormatError) as caught:
        read_modified(tmp_path, arrays)
    assert str(caught.value).startswith(f"{tmp_path / 'bad.npz'}: key '{key}': ")
    assert message in str(caught.value)


def test_object_array_is_refused(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    arrays["stamps"] = np.array([1.0, None], dtype=object)
    with pytest.raises(LogFormatError, match="key 'stamps': holds Python objects"):
        read_modified(tmp_path, arrays)


def test_not_a_zip_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "junk.npz"
    path.write_bytes(b"\x93NUMPY not really")
    with pytest.raises(LogFormatError, match=r"junk\.npz: not a dynslam recording"):
        list(open_dataset(path))


def test_damaged_member_is_refused(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    path = tmp_path / "damaged.npz"
    np.savez(path, **arrays)
    # Keep the zip directory intact but cut a member's data short.
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data[:20] if name == "ranges.npy" else data)
    with pytest.raises(LogFormatError, match=r"damaged\.npz: "):
        list(RecordingDataset(path))


def test_missing_recording(tmp_path: Path) -> None:
    with pytest.raises(DynslamError, match=r"none\.npz: no such file"):
        open_dataset(tmp_path / "none.npz")
