"""The live robot: its settings (:mod:`~dynslam.live.config`), the loop (:mod:`~dynslam.live.loop`),
its commands over LoRa (:mod:`~dynslam.live.commander`), what it writes on the side
(:mod:`~dynslam.live.outputs`), its summary (:mod:`~dynslam.live.summary`), and the loop run
against the simulated robot (:mod:`~dynslam.live.e2e`). ``dynslam live`` is
:mod:`dynslam.cli.robot`."""

from dynslam.live.commander import simplify_path
from dynslam.live.config import LiveConfig
from dynslam.live.loop import run_live
from dynslam.live.summary import LiveSummary

__all__ = ["LiveConfig", "LiveSummary", "run_live", "simplify_path"]
