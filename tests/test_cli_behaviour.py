"""How the command line behaves in a shell: exit statuses, usage against data errors, help with
defaults, closed pipes, ``--out -``, ``--topic``, ``slam --config`` and ``--resolution``."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dynslam.cli import main

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
EXE = shutil.which("dynslam") or str(Path(sys.executable).with_name("dynslam"))


def run(*argv: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [EXE, *argv], capture_output=True, text=True, timeout=timeout, check=False, cwd=cwd
    )


@pytest.fixture(scope="module")
def simdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sim")
    for name in ("moving-sensor", "stationary-walker"):
        done = run("sim", name, "--out", str(folder), "--quiet")
        assert done.returncode == 0, done.stderr
    return folder


def test_help_lists_exit_statuses_and_every_default() -> None:
    top = run("--help")
    assert top.returncode == 0
    for line in ("exit status:", "  0    done", "  1    done, but the result is below its own bar", "  130  interrupted"):
        assert line in top.stdout
    slam = run("slam", "--help").stdout
    assert "exit status:" in slam and "usage error" in slam
    flat = " ".join(slam.split())
    for default in (
        "(default: poses)", "(default: laser)", "(default: ros,png)", "(default: 0.05)",
        "(default: 16384)", "(default: 1048576)", "(default: the only one)", "(default: /odom)",
    ):
        assert default in flat, default
    assert "(default: None)" not in flat and "(default: False)" not in flat
    nav = " ".join(run("navigate", "--help").stdout.split())
    for default in ("(default: 8,-6)", "(default: 150.0)", "(default: demo-hall)", "(default: 0)"):
        assert default in nav, default
    assert nav.count("(default") == nav.count("default")  # no "(default X) (default: X)" twice


def test_usage_and_data_errors_are_told_apart(simdir: Path, tmp_path: Path) -> None:
    # Usage: argparse's own errors and wrong option values.
    done = run("slam")
    assert done.returncode == 2
    assert "dynslam slam: usage error: the following arguments are required: log, --out" in done.stderr
    done = run("slam", str(simdir / "moving-sensor.clf"), "--out", "p.txt", "--map-formats", "ros,tiff")
    assert done.returncode == 2 and "usage error: argument --map-formats: map format 'tiff'" in done.stderr
    done = run("navigate", "--goal", "north", "--out", str(tmp_path), "--no-rerun", "--quiet")
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "dynslam: usage error: --goal: expected X,Y in metres, got 'north' (see 'dynslam navigate --help')"
    )
    done = run("slam", str(simdir / "moving-sensor.clf"), "--out", str(tmp_path / "p"), "--topic", "/scan")
    assert done.returncode == 2
    assert "dynslam: usage error: --topic: only for ROS bags" in done.stderr
    # Data: files that are missing or malformed.
    done = run("slam", str(tmp_path / "none.log"), "--out", str(tmp_path / "p.txt"))
    assert done.returncode == 2
    assert done.stderr.strip() == f"dynslam: error: {tmp_path / 'none.log'}: no such file or directory"
    bad = tmp_path / "bad.toml"
    bad.write_text("loop_closure = false\nno_such_parameter = 3\n")
    done = run("slam", str(simdir / "moving-sensor.clf"), "--out", str(tmp_path / "p.txt"), "--config", str(bad))
    assert done.returncode == 2
    assert done.stderr.startswith(f"dynslam: error: {bad}: ") and "no_such_parameter" in done.stderr


def test_a_closed_pipe_ends_quietly(simdir: Path, tmp_path: Path) -> None:
    det = tmp_path / "det.jsonl"
    assert main(["detect", str(simdir / "moving-sensor.clf"), "--out", str(det), "--quiet"]) == 0
    for argv in (
        ["sim", "--list"],
        ["eval", "--json", str(det), str(simdir / "moving-sensor.truth.json")],
        ["slam", str(simdir / "moving-sensor.clf"), "--out", "-", "--format", "tum", "--quiet"],
    ):
        # The reader is gone before the command writes anything: every write meets EPIPE.
        proc = subprocess.Popen([EXE, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.close()
        err = proc.stderr.read().decode()
        assert proc.wait(timeout=300) == 0, (argv, err)
        assert err == "", (argv, err)
    # As in a shell: `dynslam eval --json ... | head -c 10`.
    shell = subprocess.run(
        f"'{EXE}' sim --list | head -c 10; exit ${{PIPESTATUS[0]}}",
        shell=True, executable="/bin/bash", capture_output=True, text=True, timeout=120, check=False,
    )
    assert shell.returncode == 0 and shell.stderr == "" and len(shell.stdout) == 10


def test_out_dash_writes_to_stdout(simdir: Path, tmp_path: Path) -> None:
    done = run("slam", str(simdir / "moving-sensor.clf"), "--out", "-", "--format", "tum", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "# stamp x y z qx qy qz qw" and len(lines) == 1 + 16
    assert all(len(line.split()) == 8 for line in lines[1:])
    # The summary goes to stderr, and no file named '-' appears.
    assert json.loads(done.stderr.strip().splitlines()[-1])["scans"] == 16
    assert not (tmp_path / "-").exists()
    done = run("detect", str(simdir / "moving-sensor.clf"), "--out", "-", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in done.stdout.splitlines()]
    assert records and {"scan", "stamp", "center", "bbox"} <= set(records[0])
    assert json.loads(done.stderr.strip().splitlines()[-1])["objects"] == len(records)
    assert not (tmp_path / "-").exists()


def test_slam_config_and_resolution(simdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = str(simdir / "moving-sensor.clf")
    config = tmp_path / "slam.toml"
    config.write_text("# fewer keyframes\nkeyframe_distance = 1.0\nkeyframe_angle = 45.0\n")
    assert main(["slam", log, "--out", str(tmp_path / "a.txt"), "--quiet", "--no-log-poses"]) == 0
    default = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert main(["slam", log, "--out", str(tmp_path / "b.txt"), "--quiet", "--no-log-poses", "--config", str(config)]) == 0
    sparse = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert sparse["keyframes"] < default["keyframes"]
    fine, coarse = tmp_path / "fine", tmp_path / "coarse"
    assert main(["slam", log, "--out", str(tmp_path / "c.txt"), "--quiet", "--map", str(fine)]) == 0
    fine_map = json.loads(capsys.readouterr().out.splitlines()[-1])["map"]
    assert main(["slam", log, "--out", str(tmp_path / "d.txt"), "--quiet", "--map", str(coarse), "--resolution", "0.1"]) == 0
    coarse_map = json.loads(capsys.readouterr().out.splitlines()[-1])["map"]
    assert fine_map["resolution"] == 0.05 and coarse_map["resolution"] == 0.1
    assert "resolution: 0.1\n" in (tmp_path / "coarse.yaml").read_text()
    assert abs(coarse_map["shape"][0] * 2 - fine_map["shape"][0]) <= 4
    assert [Path(f).name for f in coarse_map["files"]] == ["coarse.pgm", "coarse.yaml", "coarse.png"]
    with pytest.raises(SystemExit) as exit_info:  # argparse's usage errors exit from main()
        main(["slam", log, "--out", str(tmp_path / "e.txt"), "--resolution", "0"])
    assert exit_info.value.code == 2
    assert "usage error: argument --resolution: must be a finite number > 0" in capsys.readouterr().err


def test_navigate_exits_1_when_the_goal_is_not_reached(tmp_path: Path) -> None:
    done = run("navigate", "--max-time", "2", "--no-rerun", "--quiet", "--out", str(tmp_path))
    assert done.returncode == 1, done.stderr
    assert "goal" in done.stdout
    # The last line is the JSON summary, as on every command; the table shows no dict repr.
    *table, last = done.stdout.splitlines()
    summary = json.loads(last)
    assert summary["goal_reached"] is False and summary["mode"] == "goal"
    assert summary["picture"] == str(tmp_path / "summary.png") and summary["recording"] is None
    assert isinstance(summary["replans"], dict) and summary["replans"]
    assert not any("{" in line for line in table)
    replans = next(line for line in table if line.startswith("replans"))
    assert all(f"{k} {v}" in replans for k, v in summary["replans"].items())


def test_demo_writes_into_dynslam_out_and_ends_with_json(tmp_path: Path) -> None:
    done = run("demo", "--max-time", "2", "--no-rerun", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.splitlines()[-1])
    assert summary["mode"] == "explore" and summary["cycles"] > 0
    # As sim: into dynslam-out/, not loose in the current folder.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dynslam-out"]
    assert (tmp_path / "dynslam-out" / "summary.png").is_file()
    assert summary["picture"] == str(Path("dynslam-out") / "summary.png")


def test_interrupted_is_130(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    def interrupted(args: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr("dynslam.cli.logs._cmd_sim", interrupted)
    assert main(["sim", "--list"]) == 130
    assert capsys.readouterr().err == "dynslam: interrupted\n"


@pytest.mark.skipif(not (DATA / "people-stationary-robot.bag").is_file(), reason="no shared data")
def test_topic_picks_a_bag_topic(tmp_path: Path) -> None:
    bag = str(DATA / "people-stationary-robot.bag")
    done = run("detect", bag, "--poses", "fixed", "--topic", "/laser", "--out", str(tmp_path / "d.jsonl"))
    assert done.returncode == 2
    assert "no sensor_msgs/msg/LaserScan topic '/laser'; LaserScan topics: /scan" in done.stderr
    done = run("detect", bag, "--poses", "fixed", "--topic", "/scan", "--out", str(tmp_path / "d.jsonl"), "--quiet")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1])["scans"] == 1265
    # A bag without the odometry topic: scans without poses (and so no --frame base offset).
    done = run("slam", bag, "--odom-topic", "/no_odom", "--frame", "base", "--out", str(tmp_path / "p.txt"))
    assert done.returncode == 2 and "--frame base: the log gives no laser offset" in done.stderr


def test_the_console_script_environment_is_clean() -> None:
    # Python's own "Exception ignored ... BrokenPipeError" would show with PYTHONWARNINGS too.
    env = dict(os.environ, PYTHONWARNINGS="default")
    proc = subprocess.Popen([EXE, "--help"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read().decode()
    # argparse prints --help itself and exits 0; a closed pipe there is still quiet.
    assert proc.wait(timeout=60) == 0 and "Traceback" not in err, err


def test_a_broken_pipe_elsewhere_is_an_error(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    # Only standard output's reader going away is quiet: a socket's broken pipe stays an error.
    def socket_broke(args: object) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr("dynslam.cli.logs._cmd_sim", socket_broke)
    assert main(["sim", "--list"]) == 2
    assert capsys.readouterr().err == "dynslam: error: Broken pipe\n"


def test_live_summary_file_is_checked_before_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`live --summary FILE` (not --json, which elsewhere switches the output format) fails
    before it connects to anything when the file cannot be written."""
    folder = tmp_path / "taken"
    folder.mkdir()
    status = main(["live", "--lidar", "127.0.0.1:1", "--radio", "lorasim://nowhere", "--goal", "1,1", "--summary", str(folder)])
    err = capsys.readouterr().err
    assert status == 2
    assert str(folder) in err and "folder" in err and "lidar" not in err.lower()
    with pytest.raises(SystemExit):
        main(["live", "--lidar", "127.0.0.1:1", "--radio", "lorasim://nowhere", "--goal", "1,1", "--json", str(tmp_path / "s.json")])


def test_demo_without_the_viz_extra_still_prints_its_table_and_json(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """An on-robot install has no rerun-sdk or matplotlib: one line says how to get them."""
    import builtins

    real_import = builtins.__import__

    def without_viz(name: str, *args: object, **kwargs: object) -> object:
        if name.split(".")[0] in ("rerun", "matplotlib"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", without_viz)
    status = main(["demo", "--out", str(tmp_path), "--max-time", "5", "--quiet"])
    captured = capsys.readouterr()
    assert status == 0
    hints = [line for line in captured.err.splitlines() if "pip install 'dynslam[viz]'" in line]
    assert len(hints) == 2, captured.err  # the recording and the picture
    summary = json.loads(captured.out.splitlines()[-1])
    assert summary["recording"] is None and summary["picture"] is None and summary["cycles"] >= 50
    assert "collisions" in captured.out
    assert not list(tmp_path.glob("*.rrd")) and not (tmp_path / "summary.png").exists()
