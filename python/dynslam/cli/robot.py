"""The commands on the robot's side: ``lidar-emulator`` (a simulated LD-OEM on TCP), ``live``
(the robot loop) and ``sim-robot`` (a simulated robot for ``live`` to drive)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from dynslam.cli.common import Commands
from dynslam.errors import DynslamError

__all__ = ["add_commands"]


def add_commands(sub: Commands) -> None:
    """``lidar-emulator``, ``live`` and ``sim-robot``."""
    p = sub.add_parser("lidar-emulator", help="a SICK LD-OEM 1000 on TCP streaming a simulated scenario")
    _lidar_emulator_arguments(p)
    p.set_defaults(func=_cmd_lidar_emulator)

    p = sub.add_parser(
        "live",
        help="the robot loop: lidar over TCP -> SLAM -> detection -> navigation -> LoRa commands",
    )
    _live_arguments(p)
    p.set_defaults(func=_cmd_live)

    p = sub.add_parser("sim-robot", help="a simulated robot: lidar emulator and LoRa endpoint on one simulator")
    _sim_robot_arguments(p)
    p.set_defaults(func=_cmd_sim_robot)


def _lidar_emulator_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``dynslam lidar-emulator``."""
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=49152, help="TCP port (default 49152; 0: any)")
    parser.add_argument("--scenario", default="busy-hall", help="simulator scenario or world file")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed")
    parser.add_argument("--motor-hz", type=int, default=10, help="motor speed in flash, 5..20 Hz")
    parser.add_argument("--step", type=float, default=0.5, help="angle step in flash, degrees (x 0.125)")
    parser.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds (default: run until Ctrl-C)"
    )


def _cmd_lidar_emulator(args: argparse.Namespace) -> int:
    """Runs the emulator until Ctrl-C (or ``--duration``); returns the exit status."""
    from dynslam.devices.lidar.emulator import LdOemEmulator


    emu = LdOemEmulator(
        scenario=args.scenario,
        seed=args.seed,
        host=args.host,
        port=args.port,
        motor_hz=args.motor_hz,
        step_deg=args.step,
    )
    emu.start()
    print(f"LD-OEM emulator listening on {args.host}:{emu.port} (scenario {args.scenario})", flush=True)
    try:
        if args.duration is None:
            while True:
                time.sleep(1.0)
        else:
            time.sleep(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    print(f"sent {len(emu.sent_counts)} profiles over {emu.connections} connections", flush=True)
    return 0


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise DynslamError(f"--lidar: expected HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise DynslamError(f"--lidar: the port must be a number, got {port!r}") from None
    # Checked before the radio link starts, so a typo never leaves it running.
    if not 1 <= number <= 65535:
        raise DynslamError(f"--lidar: port {number} is out of 1..65535")
    return host, number


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise DynslamError(f"{what}: expected {n} numbers separated by commas, got {text!r}")
    return vals


def _live_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``dynslam live``; their defaults are :class:`~dynslam.live.LiveConfig`'s."""
    from dynslam.live.config import LiveConfig

    defaults = LiveConfig()
    parser.add_argument("--lidar", required=True, metavar="HOST:PORT", help="the LD-OEM's address, e.g. 192.168.1.10:49152")
    parser.add_argument("--radio", required=True, metavar="URL", help="the modem: serial device or pyserial URL (lorasim://... for the simulated modem)")
    parser.add_argument("--baudrate", type=int, default=defaults.link.baudrate, help="modem UART speed")
    parser.add_argument("--key-file", type=Path, default=defaults.link.key_file, help="link key file (mode 0600); default $DYNSLAM_LORA_KEY(_FILE)")
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--goal", metavar="X,Y", help="drive to this point (world frame, metres)")
    target.add_argument("--explore", action="store_true", help="explore until no frontier is reachable")
    parser.add_argument("--start", default=",".join(f"{v:g}" for v in defaults.start), metavar="X,Y,THETA",
                        help="the lidar's pose in the world frame at the start")
    parser.add_argument("--motor-hz", type=int, default=defaults.lidar.motor_hz, help="lidar motor speed (default: the device's setting)")
    parser.add_argument("--heartbeat", type=float, default=defaults.link.heartbeat_s,
                        help="heartbeat period in seconds (at most a third of the robot's watchdog)")
    parser.add_argument("--max-time", type=float, default=defaults.max_time, help="end after this many seconds")
    parser.add_argument("--no-finish", action="store_true", help="keep running when the goal is reached")
    parser.add_argument("--record", type=Path, default=defaults.outputs.record_path, metavar="LOG",
                        help="stream the scans with their pose estimates to this CARMEN log (.gz: compressed)")
    parser.add_argument("--map", type=Path, default=defaults.outputs.map_prefix, metavar="PREFIX",
                        help="write the map at the end: PREFIX.pgm + .yaml (ROS), .xml (IEEE 1873), .png")
    parser.add_argument("--rerun", type=Path, default=defaults.outputs.rerun_path, metavar="FILE.rrd", help="record to this rerun file")
    parser.add_argument("--spawn", action="store_true", help="open the rerun viewer (live)")
    parser.add_argument("--status-interval", type=float, default=defaults.outputs.status_interval,
                        help="seconds between status lines when not on a terminal")
    # Not --json: elsewhere that switches what a command prints.
    parser.add_argument("--summary", type=Path, default=None, metavar="FILE.json",
                        help="write the run's summary as JSON to this file, with the config it ran with "
                        "(its \"config\": dynslam.live.LiveConfig.from_dict reads it back)")


def _cmd_live(args: argparse.Namespace) -> int:
    """``dynslam live``: 0 when the run ended as asked (goal reached, explored, interrupted),
    1 when the lidar was lost or the loop failed, 2 when the final stop was not acknowledged."""
    from dataclasses import replace

    from dynslam.io.outputs import check_outputs, write_text
    from dynslam.live import LiveConfig, run_live

    # Before the robot moves: a run must not end in a file it cannot write.
    check_outputs([args.summary])
    host, port = _host_port(args.lidar)
    goal = None if args.goal is None else _floats(args.goal, 2, "--goal")
    x, y, theta = _floats(args.start, 3, "--start")
    defaults = LiveConfig()
    config = replace(
        defaults,
        autonomy=replace(defaults.autonomy, mode="explore" if args.explore else "goal",
                         goal=None if goal is None else (goal[0], goal[1])),
        start=(x, y, theta),
        lidar=replace(defaults.lidar, host=host, port=port, motor_hz=args.motor_hz),
        link=replace(defaults.link, radio_url=args.radio, baudrate=args.baudrate, key_file=args.key_file,
                     heartbeat_s=args.heartbeat),
        max_time=args.max_time,
        finish_on_goal=not args.no_finish,
        outputs=replace(defaults.outputs, record_path=args.record, map_prefix=args.map, rerun_path=args.rerun,
                        rerun_spawn=args.spawn, status_interval=args.status_interval),
    )
    summary = run_live(config)
    if args.summary is not None:
        write_text(args.summary, json.dumps(summary.to_dict(), indent=2, default=float))
    if summary.reason in ("lidar", "error"):
        return 1
    if not summary.stop_acked:
        return 2
    return 0


def _sim_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``dynslam sim-robot``."""
    parser.add_argument("--world", default="demo-hall", help="built-in scenario or world file (.toml/.json)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the people's paths and the noise")
    parser.add_argument("--lidar-host", default="127.0.0.1", help="address the lidar emulator listens on")
    parser.add_argument("--lidar-port", type=int, default=49152, help="its TCP port (default 49152; 0: any)")
    parser.add_argument(
        "--radio", required=True,
        help="the robot's modem: a serial device or pyserial URL (two processes: one end of a "
        "socat pty pair; lorasim:// works only inside one process)",
    )
    parser.add_argument("--baudrate", type=int, default=9600, help="modem UART speed (default 9600)")
    parser.add_argument("--key-file", type=Path, default=None, help="link key file (mode 0600); default $DYNSLAM_LORA_KEY(_FILE)")
    parser.add_argument("--watchdog", type=float, default=2.0, help="robot watchdog in seconds (default 2)")
    parser.add_argument("--rate", type=float, default=50.0, help="physics ticks per second (default 50)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    parser.add_argument("--status-interval", type=float, default=5.0, help="seconds between status lines")
    parser.add_argument(
        "--people", choices=("yielding", "oblivious"), default="yielding",
        help="people and carts give way to the robot (default), or walk through it (worst case)",
    )


def _cmd_sim_robot(args: argparse.Namespace) -> int:
    """Runs the simulated robot until Ctrl-C (or ``--duration``); returns the exit status."""
    import serial

    from dynslam.devices.radio import load_key  # the package registers lorasim://
    from dynslam.sim.robot import SimulatedRobot

    key = load_key(args.key_file)
    port: Any = args.radio
    if not str(args.radio).startswith("lorasim://"):
        port = serial.serial_for_url(args.radio, baudrate=args.baudrate, timeout=0)
    robot = SimulatedRobot(
        args.world, args.seed, key=key, lidar_host=args.lidar_host, lidar_port=args.lidar_port,
        radio_url=port, watchdog_s=args.watchdog, rate_hz=args.rate, people=args.people,
    )
    robot.start()
    print(
        f"simulated robot in {robot.sim.name} at ({robot.start_pose[0]:.2f}, {robot.start_pose[1]:.2f}); "
        f"lidar on {args.lidar_host}:{robot.lidar_port}, radio {args.radio}, watchdog {args.watchdog:g} s",
        flush=True,
    )
    t0 = time.monotonic()
    next_status = t0 + args.status_interval
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.1)
            now = time.monotonic()
            if now >= next_status:
                next_status += args.status_interval
                s = robot.summary()
                print(
                    f"t {now - t0:6.1f} s  pose ({s['pose'][0]:6.2f}, {s['pose'][1]:6.2f})  "
                    f"mode {s['mode']}  speed {robot.speed():.2f} m/s  min gap {s['min_gap_m']:.2f} m  "
                    f"collisions {s['collisions']}  watchdog stops {s['watchdog_stops']}",
                    flush=True,
                )
    except KeyboardInterrupt:
        pass
    finally:
        robot.stop()
        if port is not args.radio:
            port.close()
    print(json.dumps(robot.summary(), default=float), flush=True)
    return 0
