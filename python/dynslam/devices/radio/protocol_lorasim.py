"""pyserial URL handler for ``lorasim://``: pyserial imports ``<package>.protocol_<scheme>`` for
each package in ``serial.protocol_handler_packages`` and uses its ``Serial`` class. The simulated
modem itself is :mod:`dynslam.robot.lorasim`."""

from __future__ import annotations

from dynslam.robot.lorasim import LoraSimSerial as Serial
from dynslam.robot.lorasim import register

__all__ = ["Serial", "register"]
