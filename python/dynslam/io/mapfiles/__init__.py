"""Map files: ROS ``map_server`` maps (PGM + YAML), IEEE 1873-2015 XML grid maps, PNG pictures.

Every writer takes either an :class:`dynslam._core.OccupancyGrid` or a :class:`MapArrays`
(``classes``, ``resolution``, ``origin``). Arrays are ``(height, width)`` with **row 0 at the
bottom** (y up), the layout of ``nav_msgs/OccupancyGrid``; classes are ROS occupancy values:
-1 unknown, 0 free, 100 occupied (0..100 in between, for maps that carry them).

One format a module: :mod:`~dynslam.io.mapfiles.ros`, :mod:`~dynslam.io.mapfiles.ieee1873`,
:mod:`~dynslam.io.mapfiles.png`; the arrays they share are in :mod:`~dynslam.io.mapfiles.arrays`
and a run's set of map files (formats, names, cropping) in :mod:`~dynslam.io.mapfiles.files`.
"""

from dynslam.io.mapfiles.arrays import FREE_PIXEL, OCCUPIED_PIXEL, UNKNOWN_PIXEL, MapArrays, map_arrays
from dynslam.io.mapfiles.files import (
    CROP_MARGIN,
    DEFAULT_MAP_FORMATS,
    MAP_FORMATS,
    crop_map,
    known_window,
    map_file_names,
    parse_map_formats,
    write_map_files,
)
from dynslam.io.mapfiles.ieee1873 import IEEE1873Map, read_ieee1873, write_ieee1873
from dynslam.io.mapfiles.png import write_png
from dynslam.io.mapfiles.ros import read_ros_map, write_ros_map

__all__ = [
    "CROP_MARGIN",
    "DEFAULT_MAP_FORMATS",
    "FREE_PIXEL",
    "IEEE1873Map",
    "MAP_FORMATS",
    "MapArrays",
    "OCCUPIED_PIXEL",
    "UNKNOWN_PIXEL",
    "crop_map",
    "known_window",
    "map_arrays",
    "map_file_names",
    "parse_map_formats",
    "read_ieee1873",
    "read_ros_map",
    "write_ieee1873",
    "write_map_files",
    "write_png",
    "write_ros_map",
]
