"""The run configurations: AutonomyConfig (dynslam.autonomy.config), the drivers' LiveConfig and
ClosedLoopConfig that hold one, their validation, the config a run writes and reading it back,
and the command line taking its defaults from them."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from dynslam.autonomy.config import AutonomyConfig
from dynslam.cli import main
from dynslam.errors import DynslamError
from dynslam.live.config import LidarConfig, LinkConfig, LiveConfig, OutputsConfig
from dynslam.navigation import NavigationConfig
from dynslam.perception.detection import DetectorConfig, TrackerConfig
from dynslam.perception.slam import default_config
from dynslam.sim.closed_loop import ClosedLoopConfig, run

E2E_ROOM = Path(__file__).parent / "data" / "e2e-room.toml"
#: The figures of a run that depend on the machine, not on the config.
TIMING = ("ms_per_cycle", "ms_per_cycle_p95", "wall_s")


@pytest.mark.parametrize(
    ("config", "message"),
    [
        (AutonomyConfig(mode="dance"), "autonomy config: mode must be 'goal' or 'explore', got 'dance'"),  # type: ignore[arg-type]
        (AutonomyConfig(mode="goal"), "autonomy config: goal: mode 'goal' needs a goal (x, y)"),
        (AutonomyConfig(goal=(1.0, math.nan)), "autonomy config: goal = [1.0, nan]: item nan: expected a finite number"),
        (AutonomyConfig(goal=(1.0, 2.0, 3.0)), "autonomy config: goal must be two finite numbers (x, y), got (1.0, 2.0, 3.0)"),  # type: ignore[arg-type]
        (AutonomyConfig(resolution=0.0), "autonomy config: resolution must be a positive number of metres, got 0.0"),
        (AutonomyConfig(resolution=math.inf), "autonomy config: resolution = inf: expected a finite number"),
        (AutonomyConfig(navigation=NavigationConfig(max_speed=math.nan)),
         "autonomy config: navigation.max_speed = nan: expected a finite number"),
        (AutonomyConfig(navigation=NavigationConfig(finish_checks=-1)),
         "autonomy config: navigation.finish_checks = -1: expected a count (>= 0)"),
        (AutonomyConfig(navigation=NavigationConfig(unknown_cost="maybe")),
         "autonomy config: navigation.unknown_cost = 'maybe': expected a cost in [0, 1], 'free' or 'lethal'"),
        (AutonomyConfig(detector=DetectorConfig(tracking=TrackerConfig(gate=math.nan))),
         "autonomy config: detector.tracking.gate = nan: expected a finite number"),
        (AutonomyConfig(detector=DetectorConfig(min_fill=2.0)),
         "autonomy config: detector: min_fill = 2 is out of range: in [0, 1]"),
        (AutonomyConfig(slam={"max_speed": -1.0}), "autonomy config: slam: max_speed = -1 is out of range: in (0, 10000]"),
    ],
)
def test_a_bad_autonomy_setting_is_an_error_naming_it(config: AutonomyConfig, message: str) -> None:
    with pytest.raises(DynslamError) as error:
        config.validate()
    assert str(error.value) == message


def test_an_unknown_slam_parameter_is_named() -> None:
    with pytest.raises(DynslamError, match="autonomy config: slam: .*unknown field `bogus`"):
        AutonomyConfig(slam={"bogus": 1}).validate()


def test_the_drivers_configs_name_the_nested_setting_and_their_own() -> None:
    bad_live = [
        (LiveConfig(autonomy=AutonomyConfig(mode="goal")), "live config: autonomy.goal: mode 'goal' needs a goal"),
        (LiveConfig(lidar=LidarConfig(max_lag=math.nan)), "live config: lidar.max_lag = nan: expected a finite number"),
        (LiveConfig(link=LinkConfig(retries=-2)), "live config: link.retries = -2: expected a count"),
        (LiveConfig(autonomy=AutonomyConfig(), stale_stop_change=-0.1), "live config: stale_stop_change must be None"),
        (LiveConfig(autonomy=AutonomyConfig(), max_waypoints=0), "live config: max_waypoints must be 1..2304, got 0"),
        (LiveConfig(autonomy=AutonomyConfig(), start=(0.0, 0.0)), "live config: start must be a pose"),  # type: ignore[arg-type]
        (LiveConfig(autonomy=AutonomyConfig(), outputs=OutputsConfig(status="yes")),  # type: ignore[arg-type]
         "live config: outputs.status = 'yes': expected true or false"),
    ]
    for config, message in bad_live:
        with pytest.raises(DynslamError) as error:
            config.validate()
        assert str(error.value).startswith(message), (str(error.value), message)
    with pytest.raises(DynslamError, match="^closed-loop config: people must be 'yielding' or 'oblivious'"):
        ClosedLoopConfig(people="polite").validate()  # type: ignore[arg-type]
    with pytest.raises(DynslamError, match="^closed-loop config: autonomy.navigation.robot_radius = nan"):
        ClosedLoopConfig(AutonomyConfig(navigation=NavigationConfig(robot_radius=math.nan))).validate()
    # The defaults are valid; the live default is goal mode, waiting for its goal.
    ClosedLoopConfig().validate()
    replace(LiveConfig(), autonomy=replace(LiveConfig().autonomy, goal=(1.0, 2.0))).validate()


def test_unknown_keys_and_bad_values_in_data_or_a_file_are_named(tmp_path: Path) -> None:
    with pytest.raises(DynslamError, match=r"^run: unknown setting\(s\) autonomy.navigation.top_speed$"):
        ClosedLoopConfig.from_dict({"autonomy": {"navigation": {"top_speed": 2.0}}}, "run")
    with pytest.raises(DynslamError, match=r"^live config: unknown setting\(s\) lidar_host$"):
        LiveConfig.from_dict({"lidar_host": "10.0.0.2"})
    with pytest.raises(DynslamError, match=r"^run: \[autonomy\] must be a table, got 3$"):
        ClosedLoopConfig.from_dict({"autonomy": 3}, "run")
    written = tmp_path / "config.json"
    written.write_text('{"seed": 1, "autonomy": {"resolution": NaN}}')
    with pytest.raises(DynslamError, match=f"^{written}: autonomy.resolution = nan: expected a finite number$"):
        ClosedLoopConfig.read(written)
    written.write_text('{"seed": 1,')
    with pytest.raises(DynslamError, match=f"^{written}: closed-loop config: Expecting"):
        ClosedLoopConfig.read(written)
    written.write_text("[1, 2]")
    with pytest.raises(DynslamError, match="expected a JSON object"):
        ClosedLoopConfig.read(written)


def test_slam_holds_every_core_parameter_with_the_changes_given() -> None:
    config = AutonomyConfig(slam={"loop_closure": False})
    assert config.slam == {**default_config(), "loop_closure": False}
    assert AutonomyConfig().slam == default_config()


def test_a_written_config_reads_back_as_the_same_config(tmp_path: Path) -> None:
    live = LiveConfig(
        autonomy=AutonomyConfig(
            mode="goal", goal=(2.5, -0.5), resolution=0.1, slam={"loop_closure": False},
            detector=DetectorConfig(free_margin=0.2, comparison_ages=[0.5, 1.0], tracking=TrackerConfig(gate=8.0)),
            navigation=NavigationConfig(max_speed=0.4, unknown_cost="free", avoid_commit_weight=1.0),
        ),
        start=(-4.5, -0.5, 0.25),
        lidar=LidarConfig(host="10.0.0.2", port=2111, motor_hz=10),
        link=LinkConfig(radio_url="lorasim://x?side=host", key_file=tmp_path / "lora.key", heartbeat_s=0.5),
        stale_stop_change=None,
        max_time=30.0,
        outputs=OutputsConfig(map_prefix=tmp_path / "hall", status=False),
    )
    back = LiveConfig.read(live.write(tmp_path / "live.json"))
    assert back.to_dict() == live.to_dict()
    # Tuples come back as tuples, paths as their text, None as None.
    assert back.start == (-4.5, -0.5, 0.25) and back.autonomy.goal == (2.5, -0.5)
    assert back.link.key_file == str(tmp_path / "lora.key") and back.stale_stop_change is None
    assert back.autonomy.navigation.unknown_cost == "free" and back.autonomy.detector.tracking.gate == 8.0
    assert back == replace(live, link=replace(live.link, key_file=str(live.link.key_file)),
                           outputs=replace(live.outputs, map_prefix=str(live.outputs.map_prefix)))
    closed = ClosedLoopConfig(AutonomyConfig(mode="goal", goal=(1.0, 2.0)), scenario="busy-hall", seed=7, use_slam=False)
    assert ClosedLoopConfig.read(closed.write(tmp_path / "closed.json")) == closed


def test_a_config_that_would_not_read_back_is_not_written(tmp_path: Path) -> None:
    path = tmp_path / "config.json"
    with pytest.raises(DynslamError, match="^closed-loop config: max_time = nan: expected a finite number$"):
        ClosedLoopConfig(max_time=math.nan).write(path)
    assert not path.exists() and list(tmp_path.iterdir()) == []


def test_a_hand_written_toml_config_reads_with_the_defaults_for_the_rest(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_text('seed = 3\n[autonomy]\nmode = "goal"\ngoal = [8, -6]\n[autonomy.navigation]\nmax_speed = 0.5\n')
    config = ClosedLoopConfig.read(path)
    assert config == ClosedLoopConfig(
        AutonomyConfig(mode="goal", goal=(8, -6), navigation=NavigationConfig(max_speed=0.5)), seed=3
    )


def test_navigate_writes_the_config_it_ran_with_and_that_file_runs_the_same_run(tmp_path: Path, capsys) -> None:
    args = ["navigate", "--scenario", str(E2E_ROOM), "--goal", "2.5,-0.5", "--seed", "1", "--max-time", "6",
            "--true-poses", "--no-rerun", "--quiet", "--out", str(tmp_path)]
    main(args)
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    written = tmp_path / "config.json"
    assert line["config"] == str(written)
    config = ClosedLoopConfig.read(written)
    assert config.scenario == str(E2E_ROOM) and config.seed == 1 and config.max_time == 6.0
    assert not config.use_slam and config.autonomy.goal == (2.5, -0.5) and config.autonomy.mode == "goal"
    again = run(config)
    assert again.config == config
    figures = {k: v for k, v in again.metrics.to_dict().items() if k not in TIMING}
    assert figures == {k: line[k] for k in figures}
    assert figures["cycles"] > 20


def test_the_command_line_takes_its_defaults_from_the_configs(capsys) -> None:
    from dynslam.cli.robot import _live_arguments

    p = argparse.ArgumentParser()
    _live_arguments(p)
    args = p.parse_args(["--lidar", "h:1", "--radio", "r", "--explore"])
    live = LiveConfig()
    assert args.baudrate == live.link.baudrate and args.heartbeat == live.link.heartbeat_s
    assert args.status_interval == live.outputs.status_interval and args.max_time == live.max_time
    assert args.start == "0,0,0" and live.start == (0.0, 0.0, 0.0)
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    demo_help = " ".join(capsys.readouterr().out.split())
    closed = ClosedLoopConfig()
    assert f"(default: {closed.max_time})" in demo_help and f"(default: {closed.scenario})" in demo_help
    assert f"(default: {closed.people})" in demo_help
    with pytest.raises(SystemExit):
        main(["live", "--help"])
    live_help = " ".join(capsys.readouterr().out.split())
    assert f"modem UART speed (default: {live.link.baudrate})" in live_help
    assert f"(default: {live.link.heartbeat_s})" in live_help
