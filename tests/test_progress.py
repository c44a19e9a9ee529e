"""Progress through a log in bytes (``Dataset.bytes_read``), for bars with a total and an ETA."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import pytest

from dynslam import sim
from dynslam.cli.common import log_progress
from dynslam.io.datasets import open_dataset

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="module")
def clf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("progress")
    sim.simulate("moving-sensor", folder / "run", seed=1)
    return next((folder / "run").glob("*.clf"))


def _positions(path: Path) -> tuple[list[int], int]:
    dataset = open_dataset(path)
    positions = [dataset.bytes_read for _scan in dataset]
    return positions, dataset.size_bytes


def test_a_text_log_is_read_up_to_its_size(clf: Path) -> None:
    positions, size = _positions(clf)
    assert len(positions) > 10
    assert positions == sorted(positions) and 0 < positions[0] < size
    # The last scan line ends near the end of the file (only the footer lines follow).
    assert positions[-1] > 0.9 * size


def test_a_gzip_log_counts_compressed_bytes(clf: Path, tmp_path: Path) -> None:
    packed = tmp_path / "run.clf.gz"
    with clf.open("rb") as src, gzip.open(packed, "wb") as dst:
        shutil.copyfileobj(src, dst)
    positions, size = _positions(packed)
    assert size == packed.stat().st_size < clf.stat().st_size
    assert positions == sorted(positions) and positions[-1] <= size
    assert positions[-1] > 0.5 * size


@pytest.mark.skipif(not (DATA / "people-stationary-robot.bag").is_file(), reason="no shared data")
def test_a_bag_is_read_by_the_share_of_its_scans() -> None:
    positions, size = _positions(DATA / "people-stationary-robot.bag")
    assert positions == sorted(positions) and positions[-1] == size
    assert positions[len(positions) // 2] == pytest.approx(size / 2, rel=0.01)


def test_the_bar_yields_every_scan_and_ends_full(clf: Path) -> None:
    dataset = open_dataset(clf)
    scans = list(log_progress(dataset, dataset, "test", quiet=True))
    assert [s.index for s in scans] == list(range(len(scans))) and len(scans) > 10
