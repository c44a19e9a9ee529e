"""Outputs that never destroy anything (issue 15, section 5): no output may be an input, a full
disk leaves the previous file and names the file, and outputs are checked before the work.
"""

from __future__ import annotations

import builtins
import errno
import io
import os
import pathlib
import stat
from pathlib import Path

import pytest

from dynslam.cli import main
from dynslam.errors import DynslamError
from dynslam.io.outputs import check_outputs, replacing, write_text

ENOSPC = "No space left on device"


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    """``dynslam ARGS``: the status and stderr."""
    capsys.readouterr()
    status = main(list(args))
    return status, capsys.readouterr().err


def error_line(err: str) -> str:
    """The single ``dynslam: error:`` line of ``err``, without its prefix."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dynslam: error: "), err
    return lines[0][len("dynslam: error: ") :]


@pytest.fixture(scope="module")
def simdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """moving-sensor (16 scans) and stationary-walker (16 scans, a sensor that stands still)."""
    out = tmp_path_factory.mktemp("sim")
    for name in ("moving-sensor", "stationary-walker"):
        assert main(["sim", name, "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture
def log(simdir: Path, tmp_path: Path) -> Path:
    """A copy of the moving-sensor log, free to be destroyed by a test that fails."""
    path = tmp_path / "v.clf"
    path.write_bytes((simdir / "moving-sensor.clf").read_bytes())
    return path


# --- an output that is an input ------------------------------------------------------------------


def _links(log: Path) -> dict[str, Path]:
    symlink = log.with_name("link.clf")
    symlink.symlink_to(log.name)
    hardlink = log.with_name("hard.clf")
    os.link(log, hardlink)
    return {"same name": log, "symbolic link": symlink, "hard link": hardlink}


@pytest.mark.parametrize("command", ["slam", "detect", "detect --poses-out", "label"])
def test_an_output_that_is_the_input_log_is_refused(
    log: Path, capsys: pytest.CaptureFixture[str], command: str
) -> None:
    before = log.read_bytes()
    for how, out in _links(log).items():
        if command == "detect --poses-out":
            args = ["detect", str(log), "--out", str(log.with_name("d.jsonl")), "--poses-out", str(out)]
        else:
            args = [command, str(log), "--out", str(out)]
        status, err = run(capsys, *args, "--quiet") if command != "label" else run(capsys, *args)
        assert status == 2, (how, err)
        assert error_line(err) == f"{out}: is the input {log}; refusing to overwrite an input", how
        assert log.read_bytes() == before
    assert not log.with_name("d.jsonl").exists()


def test_detect_refuses_to_overwrite_its_config_or_poses_file(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "c.toml"
    config.write_text("min_points = 3\n")
    status, err = run(capsys, "detect", str(log), "--config", str(config), "--out", str(config))
    assert status == 2 and error_line(err) == f"{config}: is the input {config}; refusing to overwrite an input"
    assert config.read_text() == "min_points = 3\n"
    poses = tmp_path / "p.txt"
    poses.write_text("0.0 0 0 0\n")
    status, err = run(capsys, "detect", str(log), "--poses", str(poses), "--out", str(tmp_path / "d.jsonl"), "--poses-out", str(poses))
    assert status == 2 and "is the input" in error_line(err)
    assert poses.read_text() == "0.0 0 0 0\n"


def test_one_file_named_twice_as_an_output(log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o.txt"
    (tmp_path / "sub").mkdir()
    again = tmp_path / "sub" / ".." / "o.txt"
    status, err = run(capsys, "detect", str(log), "--out", str(out), "--poses-out", str(again))
    assert status == 2 and error_line(err) == f"{again}: named twice as an output (also as {out})"
    status, err = run(capsys, "slam", str(log), "--out", str(tmp_path / "m.yaml"), "--map", str(tmp_path / "m"))
    assert status == 2 and "named twice as an output" in error_line(err)


def test_sim_refuses_to_overwrite_its_world_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # A JSON world called NAME.truth.json would be replaced by the truth of the run.
    world = tmp_path / "w.truth.json"
    text = '{"name": "w", "scans": 2, "walls": [{"points": [[-3, 1], [3, 1]]}]}'
    world.write_text(text)
    status, err = run(capsys, "sim", str(world), "--out", str(tmp_path), "--quiet")
    assert status == 2 and error_line(err) == f"{world}: is the input {world}; refusing to overwrite an input"
    assert world.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.truth.json"]


# --- a full disk ---------------------------------------------------------------------------------


class _FillingFile(io.RawIOBase):
    """A file on a disk that fills after ``room`` bytes: writes then fail with ENOSPC, and the
    error names no file, as from a real write."""

    def __init__(self, path: object, room: int) -> None:
        self._file = io.FileIO(str(path), "w")
        self._room = room

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:  # type: ignore[override]
        if self._room <= 0:
            raise OSError(errno.ENOSPC, ENOSPC)
        written = self._file.write(bytes(data[: self._room]))
        self._room -= written
        return written

    def close(self) -> None:
        self._file.close()
        super().close()


@pytest.fixture
def full_disk(monkeypatch: pytest.MonkeyPatch):
    """``fill(name)``: from then on, a file whose name starts with ``name`` is opened for writing
    on a disk that fills after 64 bytes (buffered as usual, so the error may come at close)."""
    names: list[str] = []
    real_open = pathlib.Path.open

    def fake_open(file, mode="r", buffering=-1, encoding=None, errors=None, newline=None):
        if "w" not in mode or not any(Path(str(file)).name.startswith(name) for name in names):
            return builtins.open(file, mode, buffering, encoding, errors, newline)
        binary = io.BufferedWriter(_FillingFile(file, 64))
        if "b" in mode:
            return binary
        return io.TextIOWrapper(binary, encoding=encoding or "utf-8", errors=errors, newline=newline)

    def path_open(self, mode="r", *args, **kwargs):
        return fake_open(self, mode, *args, **kwargs) if "w" in mode else real_open(self, mode, *args, **kwargs)

    # The JSON Lines and poses writers call open(); everything else opens through pathlib.
    monkeypatch.setattr("dynslam.eval.detections.open", fake_open, raising=False)
    monkeypatch.setattr("dynslam.eval.slam.open", fake_open, raising=False)
    monkeypatch.setattr(pathlib.Path, "open", path_open)
    return names.append


def _assert_kept(path: Path, before: bytes, err: str, what: str | None = None) -> None:
    """``path`` still holds ``before``, no partial file is left, and the error names the file."""
    assert path.read_bytes() == before
    assert not list(path.parent.glob("*.partial"))
    message = error_line(err)
    assert message == (what or f"{path}: cannot write: {ENOSPC}")


def test_full_disk_keeps_the_previous_detections_and_poses(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], full_disk
) -> None:
    det, poses = tmp_path / "d.jsonl", tmp_path / "p.txt"
    assert run(capsys, "detect", str(log), "--out", str(det), "--poses-out", str(poses), "--quiet")[0] == 0
    det_before, poses_before = det.read_bytes(), poses.read_bytes()
    assert det_before.count(b"\n") > 2
    full_disk("d.jsonl")
    status, err = run(capsys, "detect", str(log), "--out", str(det), "--poses-out", str(poses), "--quiet")
    assert status == 2
    _assert_kept(det, det_before, err)
    full_disk("p.txt")
    status, err = run(capsys, "slam", str(log), "--out", str(poses), "--quiet")
    assert status == 2
    _assert_kept(poses, poses_before, err)


def test_full_disk_keeps_the_previous_map(log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], full_disk) -> None:
    prefix = tmp_path / "maps" / "m"
    assert run(capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--map", str(prefix), "--quiet")[0] == 0
    xml = prefix.with_name("m.png")
    before = xml.read_bytes()
    full_disk("m.png")
    status, err = run(capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--map", str(prefix), "--quiet")
    assert status == 2
    _assert_kept(xml, before, err)


def test_full_disk_keeps_the_previous_truth_files(
    simdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], full_disk
) -> None:
    assert run(capsys, "sim", "stationary-walker", "--out", str(tmp_path), "--quiet")[0] == 0
    log, truth = tmp_path / "stationary-walker.clf", tmp_path / "stationary-walker.truth.json"
    log_before, truth_before = log.read_bytes(), truth.read_bytes()
    # The log and its truth are replaced together or not at all: a new log beside the old
    # truth would be a pair that does not match.
    for full in (truth, log):
        full_disk(full.name)
        status, err = run(capsys, "sim", "stationary-walker", "--out", str(tmp_path), "--quiet", "--seed", "3")
        assert status == 2
        _assert_kept(full, truth_before if full == truth else log_before, err)
        assert log.read_bytes() == log_before and truth.read_bytes() == truth_before

    labels = tmp_path / "labels.truth.json"
    labels.write_text("previous")
    full_disk("labels.truth.json")
    status, err = run(capsys, "label", str(simdir / "stationary-walker.clf"), "--out", str(labels))
    assert status == 2
    # The labeller names the file it was given: the temporary one beside the output.
    _assert_kept(labels, b"previous", err, f"{labels}: cannot write: {ENOSPC}")


# --- outputs are checked before the work ---------------------------------------------------------


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Reading a log or simulating fails the test: the outputs must be refused first."""

    def fail(*args: object, **kwargs: object) -> None:
        raise AssertionError("the work started before the outputs were checked")

    monkeypatch.setattr("dynslam.io.datasets.open_dataset", fail)
    monkeypatch.setattr("dynslam.sim.world.iter_scans", fail)


@pytest.mark.parametrize(
    ("args", "bad", "problem"),
    [
        (["slam", "{log}", "--out", "{tmp}/missing/p.txt"], "{tmp}/missing/p.txt", "cannot write: folder {tmp}/missing does not exist"),
        (["slam", "{log}", "--out", "{tmp}"], "{tmp}", "is a folder, not a file to write"),
        (["slam", "{log}", "--out", "{tmp}/p.txt", "--map", "{log}/m"], "{log}/m.pgm", "cannot write: folder {log} is not a folder"),
        (["detect", "{log}", "--out", "{tmp}/missing/d.jsonl"], "{tmp}/missing/d.jsonl", "cannot write: folder {tmp}/missing does not exist"),
        (["detect", "{log}", "--out", "{tmp}/d.jsonl", "--poses-out", "{tmp}/no/p.txt"], "{tmp}/no/p.txt", "cannot write: folder {tmp}/no does not exist"),
        (["label", "{log}", "--out", "{tmp}/missing/t.json"], "{tmp}/missing/t.json", "cannot write: folder {tmp}/missing does not exist"),
        (["sim", "moving-sensor", "--out", "{log}"], "{log}/moving-sensor.clf", "cannot write: folder {log} is not a folder"),
    ],
)
def test_outputs_are_checked_before_the_work(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], no_work: None, args: list[str], bad: str, problem: str
) -> None:
    def fill(text: str) -> str:
        return text.format(log=log, tmp=tmp_path)

    status, err = run(capsys, *map(fill, args))
    assert status == 2
    assert error_line(err) == f"{fill(bad)}: {fill(problem)}"


def test_the_map_folder_is_made(log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prefix = tmp_path / "new" / "deeper" / "m"
    status, err = run(capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--map", str(prefix), "--quiet")
    assert status == 0, err
    assert sorted(p.name for p in prefix.parent.iterdir()) == ["m.pgm", "m.png", "m.yaml"]


# --- the helpers ---------------------------------------------------------------------------------


def test_replacing_keeps_permissions_and_links(tmp_path: Path) -> None:
    target = tmp_path / "t.txt"
    target.write_text("old")
    target.chmod(0o640)
    link = tmp_path / "link.txt"
    link.symlink_to(target.name)
    write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.txt", "t.txt"]


def test_replacing_leaves_nothing_when_the_writer_fails(tmp_path: Path) -> None:
    target = tmp_path / "t.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="writer broke"), replacing(target) as partial:
        partial.write_text("half")
        raise RuntimeError("writer broke")
    assert target.read_text() == "old" and not partial.exists()
    with pytest.raises(DynslamError, match=rf"^{target}: cannot write: "), replacing(target) as partial:
        partial.mkdir()  # the writer's open would fail alike: an OSError about the output
        partial.rmdir()
        raise IsADirectoryError(errno.EISDIR, "Is a directory")
    assert target.read_text() == "old"


def test_check_outputs_accepts_new_files_and_made_folders(tmp_path: Path) -> None:
    check_outputs([tmp_path / "new.txt", None], [tmp_path / "absent-input"])
    check_outputs([tmp_path / "a" / "b" / "new.txt"], make_folders=True)
    with pytest.raises(DynslamError, match="does not exist"):
        check_outputs([tmp_path / "a" / "b" / "new.txt"])
