"""The map as arrays, what every map file format reads and writes.

Every writer takes either an :class:`dynslam._core.OccupancyGrid` or a :class:`MapArrays`
(``classes``, ``resolution``, ``origin``). Arrays are ``(height, width)`` with **row 0 at the
bottom** (y up), the layout of ``nav_msgs/OccupancyGrid``; classes are ROS occupancy values:
-1 unknown, 0 free, 100 occupied (0..100 in between, for maps that carry them).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from dynslam.errors import DynslamError

__all__ = ["FREE_PIXEL", "OCCUPIED_PIXEL", "UNKNOWN_PIXEL", "MapArrays", "map_arrays", "map_pixels"]

#: PGM/PNG grey of occupied cells (``map_saver``).
OCCUPIED_PIXEL = 0
#: PGM/PNG grey of free cells (``map_saver``).
FREE_PIXEL = 254
#: PGM/PNG grey of unknown cells (``map_saver``).
UNKNOWN_PIXEL = 205
#: ``map_saver``'s rule: occupancy >= this is drawn occupied ...
SAVER_OCCUPIED = 65
#: ... and 0 <= occupancy <= this free.
SAVER_FREE = 25

class MapArrays(NamedTuple):
    """A map as arrays: what :func:`read_ros_map` returns and every writer accepts."""

    #: (height, width) ROS occupancy, row 0 at the bottom: -1 unknown, 0 free, 100 occupied.
    classes: np.ndarray
    #: Metres per cell.
    resolution: float
    #: Pose (x, y, yaw) of the lower-left corner of cell (0, 0).
    origin: tuple[float, float, float]


def map_arrays(grid_or_arrays: Any) -> MapArrays:
    """A grid (anything with ``classify()``, ``resolution``, ``origin``) or a
    ``(classes, resolution, origin)`` triple as checked :class:`MapArrays`."""
    obj = grid_or_arrays
    if hasattr(obj, "classify") and hasattr(obj, "resolution") and hasattr(obj, "origin"):
        classes = np.asarray(obj.classify())
        origin = tuple(float(v) for v in obj.origin)
        resolution = float(obj.resolution)
    else:
        try:
            classes, resolution, origin = obj
        except (TypeError, ValueError):
            raise DynslamError(
                "expected an OccupancyGrid or (classes, resolution, origin), "
                f"got {type(obj).__name__}"
            ) from None
        classes = np.asarray(classes)
        resolution = float(resolution)
        origin = tuple(float(v) for v in origin)
    if classes.ndim != 2 or classes.shape[0] == 0 or classes.shape[1] == 0:
        raise DynslamError(f"classes must be a non-empty 2-D array, got shape {classes.shape}")
    if not np.issubdtype(classes.dtype, np.integer):
        raise DynslamError(f"classes must be integers (ROS occupancy), got {classes.dtype}")
    if classes.size and (classes.min() < -1 or classes.max() > 100):
        raise DynslamError(
            f"classes must be ROS occupancy in -1..100, got {classes.min()}..{classes.max()}"
        )
    if not (np.isfinite(resolution) and resolution > 0):
        raise DynslamError(f"resolution must be finite and > 0, got {resolution}")
    if len(origin) == 2:
        origin = (origin[0], origin[1], 0.0)
    if len(origin) != 3 or not all(np.isfinite(origin)):
        raise DynslamError(f"origin must be finite (x, y) or (x, y, yaw), got {origin}")
    return MapArrays(classes.astype(np.int8), resolution, (origin[0], origin[1], origin[2]))


def map_pixels(classes: np.ndarray) -> np.ndarray:
    """``map_saver`` colours, flipped so that image row 0 is the top of the map."""
    pix = np.full(classes.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    pix[classes >= SAVER_OCCUPIED] = OCCUPIED_PIXEL
    pix[(classes >= 0) & (classes <= SAVER_FREE)] = FREE_PIXEL
    return np.ascontiguousarray(pix[::-1])
