"""pyserial URL handler for ``lorasim://``: pyserial imports ``<package>.protocol_<scheme>`` for
each package in ``serial.protocol_handler_packages`` and uses its ``Serial`` class. The simulated
modem itself is :mod:`dynslam.devices.radio.lorasim`."""

from __future__ import annotations

from dynslam.devices.radio.lorasim import LoraSimSerial as Serial
from dynslam.devices.radio.lorasim import register

__all__ = ["Serial", "register"]
