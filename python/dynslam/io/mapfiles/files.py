"""The map files of a run: which formats, their names, and the map cut to its known cells.

A grid sized for a whole run is mostly unknown cells (73.6 % of FR079's 896 x 960).
:func:`write_map_files` cuts the map to its known cells plus :data:`CROP_MARGIN` (0.5 m) on each
side (:func:`crop_map`) before writing, and writes the ``origin`` of the cut map's cell (0, 0),
moved along the map's axes, so every cell keeps its place in the world.


Every writer writes a temporary file beside its output and renames it over the output once
complete (:func:`dynslam.io.outputs.replacing`): a full disk leaves the previous map as it was, and
the error names the file.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dynslam.errors import DynslamError
from dynslam.io.mapfiles.arrays import MapArrays, map_arrays
from dynslam.io.mapfiles.ieee1873 import write_ieee1873
from dynslam.io.mapfiles.png import write_png
from dynslam.io.mapfiles.ros import write_ros_map

__all__ = ["CROP_MARGIN", "DEFAULT_MAP_FORMATS", "MAP_FORMATS", "crop_map", "known_window", "map_file_names", "parse_map_formats", "write_map_files"]

#: The formats :func:`write_map_files` knows, and the suffixes of their files.
MAP_FORMATS: dict[str, tuple[str, ...]] = {
    "ros": (".pgm", ".yaml"),
    "png": (".png",),
    "ieee1873": (".xml",),
    "ieee1873.gz": (".xml.gz",),
}
#: What :func:`write_map_files` writes unless told otherwise: the IEEE 1873 XML, one element per
#: cell (33 MB for FR079), is opt-in.
DEFAULT_MAP_FORMATS = ("ros", "png")
#: Known cells kept around the known area when a written map is cropped (metres).
CROP_MARGIN = 0.5


def parse_map_formats(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"ros,png,ieee1873"`` (or a sequence of names) as a checked tuple of :data:`MAP_FORMATS`
    names, in the given order, without repeats; raises :class:`DynslamError` naming a bad one."""
    names = [n.strip() for n in text.split(",")] if isinstance(text, str) else [str(n) for n in text]
    out: list[str] = []
    for name in names:
        if name not in MAP_FORMATS:
            raise DynslamError(
                f"map format {name!r} is not one of {', '.join(MAP_FORMATS)}"
            )
        if name not in out:
            out.append(name)
    if not out:
        raise DynslamError("no map format given")
    return tuple(out)


def map_file_names(
    prefix: str | Path, formats: str | Sequence[str] = DEFAULT_MAP_FORMATS
) -> list[Path]:
    """The files :func:`write_map_files` writes for ``formats``, in their order: ``ros``
    ``PREFIX.pgm`` + ``PREFIX.yaml``, ``png`` ``PREFIX.png``, ``ieee1873`` ``PREFIX.xml``
    (``ieee1873.gz``: ``PREFIX.xml.gz``)."""
    prefix = Path(prefix)
    return [
        prefix.with_name(prefix.name + suffix)
        for name in parse_map_formats(formats)
        for suffix in MAP_FORMATS[name]
    ]


def known_window(classes: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    """Rows and columns of the smallest box holding every known cell (class != -1) of
    ``classes``, grown by ``margin`` cells on each side within the array; None when no cell is
    known."""
    known = np.asarray(classes) != -1
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    if rows.size == 0:
        return None
    height, width = known.shape
    return (
        slice(max(int(rows[0]) - margin, 0), min(int(rows[-1]) + 1 + margin, height)),
        slice(max(int(cols[0]) - margin, 0), min(int(cols[-1]) + 1 + margin, width)),
    )


def _shifted_origin(
    origin: tuple[float, float, float], resolution: float, row0: int, col0: int
) -> tuple[float, float, float]:
    """The origin of the map whose cell (0, 0) is cell (``row0``, ``col0``) of a map with
    ``origin``: moved along the map's own axes (rotated by its yaw)."""
    x, y, yaw = origin
    dx, dy = col0 * resolution, row0 * resolution
    c, s = math.cos(yaw), math.sin(yaw)
    # 12 significant digits: -11.6, not -11.600000000000001 (far below a cell either way).
    return (float(f"{x + c * dx - s * dy:.12g}"), float(f"{y + s * dx + c * dy:.12g}"), yaw)


def crop_map(grid_or_arrays: Any, margin: float = CROP_MARGIN) -> MapArrays:
    """The map cut to its known cells plus ``margin`` metres (whole cells, rounded up) on every
    side, with the ``origin`` of the cut map's cell (0, 0): every kept cell keeps its place in
    the world. A map with no known cell is returned whole."""
    m = map_arrays(grid_or_arrays)
    window = known_window(m.classes, _margin_cells(margin, m.resolution))
    if window is None:
        return m
    rows, cols = window
    return MapArrays(
        np.ascontiguousarray(m.classes[rows, cols]),
        m.resolution,
        _shifted_origin(m.origin, m.resolution, rows.start, cols.start),
    )


def _margin_cells(margin: float, resolution: float) -> int:
    if not (math.isfinite(margin) and margin >= 0):
        raise DynslamError(f"margin must be finite and >= 0, got {margin}")
    return math.ceil(margin / resolution - 1e-9)


class _CroppedGrid:
    """A window of a grid, with what :func:`write_ieee1873` and :func:`map_arrays` read from a
    grid (``classify``, ``probabilities``, ``log_odds``, ``resolution``, ``origin``)."""

    def __init__(self, grid: Any, rows: slice, cols: slice) -> None:
        self._grid, self._rows, self._cols = grid, rows, cols
        self.resolution = float(grid.resolution)
        x, y = (float(v) for v in grid.origin)
        ox, oy, _ = _shifted_origin((x, y, 0.0), self.resolution, rows.start, cols.start)
        self.origin = (ox, oy)

    def _cut(self, array: Any) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(array)[self._rows, self._cols])

    def classify(self) -> np.ndarray:
        return self._cut(self._grid.classify())

    def probabilities(self) -> np.ndarray:
        return self._cut(self._grid.probabilities())

    def log_odds(self) -> np.ndarray:
        return self._cut(self._grid.log_odds())


def write_map_files(
    prefix: str | Path,
    grid_or_arrays: Any,
    formats: str | Sequence[str] = DEFAULT_MAP_FORMATS,
    *,
    crop: bool = True,
    margin: float = CROP_MARGIN,
) -> list[Path]:
    """Write the map in ``formats`` (:data:`MAP_FORMATS`; default ROS PGM + YAML and PNG) under
    ``PREFIX``, making ``PREFIX``'s folder if need be; returns the paths
    (:func:`map_file_names`).

    With ``crop`` (the default) the map is first cut to its known cells plus ``margin`` metres
    (:func:`crop_map`): a grid sized for the whole run holds mostly unknown cells (73.6 % of
    FR079's). The written ``origin`` is that of the cut map, so each cell keeps its place.
    """
    names = parse_map_formats(formats)
    prefix = Path(prefix)
    if prefix.parent != Path(""):
        prefix.parent.mkdir(parents=True, exist_ok=True)
    m = map_arrays(grid_or_arrays)
    source: Any = grid_or_arrays
    if crop:
        window = known_window(m.classes, _margin_cells(margin, m.resolution))
        if window is not None:
            rows, cols = window
            m = MapArrays(
                np.ascontiguousarray(m.classes[rows, cols]),
                m.resolution,
                _shifted_origin(m.origin, m.resolution, rows.start, cols.start),
            )
            is_grid = hasattr(grid_or_arrays, "probabilities") and hasattr(grid_or_arrays, "log_odds")
            source = _CroppedGrid(grid_or_arrays, rows, cols) if is_grid else m
    else:
        source = grid_or_arrays if hasattr(grid_or_arrays, "probabilities") else m
    paths = map_file_names(prefix, names)
    created = _dt.datetime.now(_dt.timezone.utc)  # one stamp for .xml and .xml.gz
    for name in names:
        if name == "ros":
            write_ros_map(prefix, m)
        elif name == "png":
            write_png(prefix.with_name(prefix.name + ".png"), m)
        else:
            xml = prefix.with_name(prefix.name + MAP_FORMATS[name][0])
            write_ieee1873(xml, source, created=created)
    return paths
