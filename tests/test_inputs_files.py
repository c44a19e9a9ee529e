"""Hand-written inputs that cost more than they are worth (issue 15, section 4): world files and
detector configurations that are not UTF-8 or hold NaN, worlds too long or named like paths, and
a truth file of another log.

Every refusal is one line naming the file and the problem, with exit status 2, and nothing is
written.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dynslam.cli import main
from dynslam.errors import DynslamError
from dynslam.io.config import check_config, read_config, read_text
from dynslam.perception.detection import DetectorConfig
from dynslam.sim import DEFAULT_MAX_SCANS

WORLD = """name = "{name}"
scans = {scans}
[lidar]
fov_deg = 180.0
step_deg = 1.0
[[walls]]
points = [[-3.0, 1.0], [3.0, 1.0]]
"""


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``dynslam ARGS``: the status, stdout and stderr."""
    capsys.readouterr()
    status = main(list(args))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def error_line(err: str) -> str:
    """The single ``dynslam: error:`` line of ``err``, without its prefix."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dynslam: error: "), err
    return lines[0][len("dynslam: error: ") :]


def tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# --- text that is not UTF-8 ----------------------------------------------------------------------


def test_a_world_file_that_is_not_utf8(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    world = tmp_path / "w.toml"
    head = WORLD.format(name="w", scans=4).encode() + b'description = "caf'
    world.write_bytes(head + b'\xe9"\n')
    out = tmp_path / "out"
    status, _, err = run(capsys, "sim", str(world), "--out", str(out), "--quiet")
    assert status == 2
    line = head.count(b"\n") + 1
    assert error_line(err) == (
        f"{world}:{line}: world file is not UTF-8 text (byte {len(head)}: invalid continuation byte)"
    )
    assert not out.exists()


def test_a_detector_config_that_is_not_utf8(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "c.toml"
    config.write_bytes(b"\xff\xfe" + "min_points = 3\n".encode("utf-16-le"))
    log = tmp_path / "a.log"
    log.write_text("FLASER 2 1 1 0 0 0 0 0 0 1.0 h 1.0\n")
    status, _, err = run(capsys, "detect", str(log), "--config", str(config), "--out", str(tmp_path / "d.jsonl"))
    assert status == 2
    assert error_line(err) == f"{config}:1: detector config is not UTF-8 text (byte 0: invalid start byte)"
    assert not (tmp_path / "d.jsonl").exists()


def test_a_footprint_file_that_is_not_utf8(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    footprint = tmp_path / "fp.toml"
    footprint.write_bytes(b"# \xb0 in Latin-1\npolygon = [[0, 0], [1, 0], [1, 1]]\n")
    log = tmp_path / "a.log"
    log.write_text("FLASER 2 1 1 0 0 0 0 0 0 1.0 h 1.0\n")
    out = tmp_path / "p.txt"
    status, _, err = run(capsys, "slam", str(log), "--footprint", str(footprint), "--out", str(out), "--quiet")
    assert status == 2
    assert error_line(err) == f"{footprint}:1: footprint is not UTF-8 text (byte 2: invalid start byte)"
    assert not out.exists()


def test_read_text_names_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(DynslamError, match=r"none\.toml: cannot read world file: No such file"):
        read_text(tmp_path / "none.toml", "world file")
    assert read_text(_write(tmp_path / "ok.toml", "a = 1\n"), "x") == "a = 1\n"


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# --- detector configurations ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("free_margin = nan\n", "free_margin = nan: expected a finite number"),
        ("free_margin = -inf\n", "free_margin = -inf: expected a finite number"),
        ("[tracking]\ngate = nan\n", "tracking.gate = nan: expected a finite number"),
        ("comparison_ages = [0.3, inf]\n", "comparison_ages = [0.3, inf]: item inf: expected a finite number"),
        ("min_points = -1\n", "min_points = -1: expected a count (>= 0)"),
        ("min_points = 1.5\n", "min_points = 1.5: expected a whole number"),
        ("mode = 3\n", "mode = 3: expected a string"),
        ("no_return_is_free = 1\n", "no_return_is_free = 1: expected true or false"),
        ("cluster_tolerance = true\n", "cluster_tolerance = true: expected a number"),
        ("tracking = 2\n", "[tracking] must be a table, got 2"),
        ("min_points = \n", "detector config: Invalid value (at line 1, column 14)"),
    ],
)
def test_a_bad_detector_value_is_named_by_its_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str
) -> None:
    config = _write(tmp_path / "c.toml", text)
    log = tmp_path / "a.log"
    log.write_text("FLASER 2 1 1 0 0 0 0 0 0 1.0 h 1.0\n")
    status, _, err = run(capsys, "detect", str(log), "--config", str(config), "--out", str(tmp_path / "d.jsonl"))
    assert status == 2
    # Not "expected value at line 1 column 42", a place in the JSON handed to the core.
    assert error_line(err) == f"{config}: {message}"


def test_good_configs_pass_the_check(tmp_path: Path) -> None:
    text = "free_margin = 0.2\nmin_points = 4\ncomparison_ages = [0.5, 1]\n[tracking]\ngate = 9\n"
    data = read_config(_write(tmp_path / "c.toml", text), DetectorConfig)
    config = DetectorConfig.from_dict(data)
    assert config.min_points == 4 and config.tracking.gate == 9.0
    check_config(DetectorConfig().to_dict(), DetectorConfig, "defaults")
    # Unknown keys are left to from_dict, which names them.
    check_config({"bogus": float("nan")}, DetectorConfig, "c")


# --- world files ---------------------------------------------------------------------------------


def test_a_world_of_too_many_scans_is_refused_before_anything_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world = _write(tmp_path / "long.toml", WORLD.format(name="long", scans=1_000_000_000))
    out = tmp_path / "out"
    status, _, err = run(capsys, "sim", str(world), "--out", str(out), "--quiet")
    assert status == 2
    assert error_line(err) == (
        f"{world}: scans = 1000000000 is more than max_scans = {DEFAULT_MAX_SCANS} "
        "(--max-scans raises the limit)"
    )
    assert not out.exists()
    # The flag moves the bound both ways.
    small = _write(tmp_path / "small.toml", WORLD.format(name="small", scans=5))
    status, _, err = run(capsys, "sim", str(small), "--out", str(out), "--quiet", "--max-scans", "4")
    assert status == 2 and "scans = 5 is more than max_scans = 4" in error_line(err)
    status, stdout, err = run(capsys, "sim", str(small), "--out", str(out), "--quiet", "--max-scans", "5")
    assert status == 0, err
    assert "5 scans of 181 beams" in stdout


@pytest.mark.parametrize(
    ("name", "problem"),
    [
        ("../../x", "starts with '.'"),
        ("sub/../../x", "holds '/'"),
        ("/tmp/x", "holds '/'"),
        ("a\\\\b", "holds '\\\\'"),
        ("", "is empty"),
        (".hidden", "starts with '.'"),
        ("tab\\there", "holds '\\t'"),
        ("x" * 201, "is longer than 200 bytes"),
    ],
)
def test_a_world_name_must_be_a_plain_file_stem(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, problem: str
) -> None:
    root = tmp_path / "root"
    out = root / "a" / "b" / "out"
    out.mkdir(parents=True)
    world = _write(root / "w.toml", WORLD.format(name=name, scans=2))
    status, _, err = run(capsys, "sim", str(world), "--out", str(out), "--quiet")
    assert status == 2
    message = error_line(err)
    assert message.startswith(f"{world}: name ") and problem in message, message
    assert message.endswith("so it must be a plain file name")
    assert tree(root) == ["a", "a/b", "a/b/out", "w.toml"]


# --- a truth file of another log -----------------------------------------------------------------


def test_eval_refuses_a_truth_of_another_scenario_with_as_many_scans(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("moving-sensor", "stationary-walker"):  # 16 scans each, 1.2 s and 0.5 s apart
        assert main(["sim", name, "--out", str(tmp_path), "--quiet"]) == 0
    det = tmp_path / "det.jsonl"
    assert main(["detect", str(tmp_path / "moving-sensor.clf"), "--out", str(det), "--quiet"]) == 0
    first = json.loads(det.read_text().splitlines()[0])
    status, _, err = run(capsys, "eval", str(det), str(tmp_path / "stationary-walker.truth.json"))
    assert status == 2
    truth = json.loads((tmp_path / "stationary-walker.truth.json").read_text())
    expected = truth["scans"][first["scan"]]["stamp"]
    assert error_line(err) == (
        f"{det}:1: scan {first['scan']} has stamp {first['stamp']!r}, but scan {first['scan']} of "
        f"{tmp_path / 'stationary-walker.truth.json'} (scenario 'stationary-walker') has stamp "
        f"{expected!r}: the detections are of another log"
    )
    status, out, err = run(capsys, "eval", str(det), str(tmp_path / "moving-sensor.truth.json"), "--json")
    assert status == 0, err
    assert json.loads(out)["tp"] > 0
