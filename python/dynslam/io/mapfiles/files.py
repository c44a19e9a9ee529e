"""Map files: ROS ``map_server`` maps (PGM + YAML), IEEE 1873-2015 XML grid maps, PNG pictures.

Every writer takes either an :class:`dynslam._core.OccupancyGrid` or a :class:`MapArrays`
(``classes``, ``resolution``, ``origin``). Arrays are ``(height, width)`` with **row 0 at the
bottom** (y up), the layout of ``nav_msgs/OccupancyGrid``; classes are ROS occupancy values:
-1 unknown, 0 free, 100 occupied (0..100 in between, for maps that carry them).

ROS ``map_server`` (http://wiki.ros.org/map_server)
----------------------------------------------------
:func:`write_ros_map` writes ``PREFIX.pgm`` and ``PREFIX.yaml`` as ``map_saver`` does: a binary
8-bit PGM (P5, maxval 255) whose row 0 is the **top** of the map, occupied cells black (0), free
cells white (254), unknown 205 (a value >= 65 is occupied, 0..25 free, the rest unknown, the
rule of ``map_saver``); and the YAML fields ``image`` (relative to the YAML file),
``resolution`` (m/pixel), ``origin`` ``[x, y, yaw]`` (the pose of the lower-left pixel, yaw
counter-clockwise), ``negate: 0``, ``occupied_thresh: 0.65``, ``free_thresh: 0.196`` and
``mode: trinary``.

:func:`read_ros_map` reads that specification as map_server does: the YAML is parsed by PyYAML
(any YAML map_server takes: block or flow style, ``{image: m.png, ...}``, lists over several
lines, quotes, comments) and must give the required fields ``image``, ``resolution``,
``origin``, ``occupied_thresh``, ``free_thresh``, ``negate`` and may give ``mode``
(``trinary``, the default; ``scale``; ``raw``). The image is read by Pillow, so PGM (P5/P2, any
maxval), PNG, BMP and the rest load; the grey of a colour pixel is the mean of its colour
channels (16-bit images scaled to 0..255), and in ``scale`` mode a pixel that is not opaque is
unknown. A pixel ``x`` becomes ``p = (255 - x) / 255`` (``negate: 0``) or ``p = x / 255``
(``negate: 1``); ``trinary`` gives 100 if ``p > occupied_thresh``, 0 if ``p < free_thresh``,
else -1; ``scale`` gives 100, 0, or ``99 * (p - free_thresh) / (occupied_thresh -
free_thresh)`` between; ``raw`` gives ``x``. Errors are :class:`~dynslam.errors.LogFormatError`
naming the file and the line of the field (or the YAML syntax error).

IEEE 1873-2015 (Robot Map Data Representation for Navigation)
---------------------------------------------------------------
The standard's XML schema (XSD) is **not available** to us: IEEE sells the document, and no
copy of the XSD is in the public material we could search. What we implemented follows the
published description of the standard (F. Amigoni et al., "A Standard for Map Data
Representation: IEEE 1873-2015 Facilitates Interoperability Between Robots", IEEE Robotics &
Automation Magazine 25(1), March 2018, doi:10.1109/MRA.2017.2746179: a map has metadata, a local
coordinate system placed by an offset, and its data; a grid map has a number of cells along x
and y, a resolution, a palette giving the meaning of cell values, and the cells) and, for the
element and attribute names, the one public file we found written to the standard, the
``map_saver`` script of Team Native (LofaroLabs, George Mason University, 2016) that "saves the
same map in IEEE Std 1873-2015". That file's structure, which :func:`write_ieee1873` writes::

    <grid_map id="..." mdr_version="IEEE Std 1873-2015"
              num_cells_x="W" num_cells_y="H" resolution="0.05">
      <metadata>
        <authors><author>...</author></authors>
        <license>...</license> <copyright_owner>...</copyright_owner>
        <description>...</description> <map_location>...</map_location>
        <creation_date>ISO 8601</creation_date> <last_modified>ISO 8601</last_modified>
      </metadata>
      <offset offset_x="x" offset_y="y" theta="yaw"/>
      <palette_elements>
        <palette value_start="0" value_end="100" meaning="..."/>
        <palette value_start="-1" value_end="-1" meaning="..."/>
      </palette_elements>
      <cells>
        <cell x="i" y="j" value="v"/>   (W x H of them; y = 0 is the row at the offset)
      </cells>
    </grid_map>

:func:`write_ieee1873` streams the cells row by row (memory stays one row whatever the map's
size) and gzips the file when its name ends in ``.gz``; :func:`read_ieee1873` reads both.
The format is one element per cell: 33 MB for FR079 uncropped, so :func:`write_map_files`
writes it only when asked (``ieee1873`` or ``ieee1873.gz`` in ``formats``).

Deviations from that file, all small: its ``map_type='1'`` attribute is left out (we do not know
what the standard's enumeration means), its second ``<palette>`` is closed (the original is not
well-formed XML), every ``<palette>`` has a ``value_end``, and its commented-out
``<coordinate_system/>`` is left out. Values are ROS occupancy: 0..100 is the occupancy
probability in percent, -1 unknown (for a grid: cells never observed). The offset is the world
pose of the lower-left corner of cell (0, 0). :func:`read_ieee1873` checks this structure:
required elements and attributes, numeric types, cell indices in range and unique, the cell
count ``num_cells_x × num_cells_y``, values inside the declared palette; a
:class:`~dynslam.errors.LogFormatError` names the element at fault.

PNG
---
:func:`write_png` writes an 8-bit grayscale PNG with the PGM's colours, north (+y) at the top,
with :mod:`zlib` and :mod:`struct` only.

Cropping
--------
A grid sized for a whole run is mostly unknown cells (73.6 % of FR079's 896 x 960).
:func:`write_map_files` cuts the map to its known cells plus :data:`CROP_MARGIN` (0.5 m) on each
side (:func:`crop_map`) before writing, and writes the ``origin`` of the cut map's cell (0, 0),
moved along the map's axes, so every cell keeps its place in the world.

Every writer writes a temporary file beside its output and renames it over the output once
complete (:func:`dynslam.outputs.replacing`): a full disk leaves the previous map as it was, and
the error names the file.
"""

from __future__ import annotations

import datetime as _dt
import gzip
import io as _io
import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple
from xml.etree import ElementTree as ET
from xml.sax.saxutils import escape, quoteattr

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from dynslam.errors import DynslamError, LogFormatError
from dynslam.outputs import replacing, write_bytes, write_text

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
#: The thresholds :func:`write_ros_map` puts in the YAML (the map_server wiki's example values).
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
#: Value of the ``mdr_version`` attribute of the IEEE 1873 files we write.
MDR_VERSION = "IEEE Std 1873-2015"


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


def _pixels(classes: np.ndarray) -> np.ndarray:
    """``map_saver`` colours, flipped so that image row 0 is the top of the map."""
    pix = np.full(classes.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    pix[classes >= SAVER_OCCUPIED] = OCCUPIED_PIXEL
    pix[(classes >= 0) & (classes <= SAVER_FREE)] = FREE_PIXEL
    return np.ascontiguousarray(pix[::-1])


# --------------------------------------------------------------------------------------------
# ROS map_server
# --------------------------------------------------------------------------------------------


def write_ros_map(prefix: str | Path, grid_or_arrays: Any) -> tuple[Path, Path]:
    """Write ``PREFIX.pgm`` and ``PREFIX.yaml`` (ROS ``map_server`` format); returns both paths."""
    m = map_arrays(grid_or_arrays)
    prefix = Path(prefix)
    pgm = prefix.with_name(prefix.name + ".pgm")
    yaml_path = prefix.with_name(prefix.name + ".yaml")
    height, width = m.classes.shape
    header = f"P5\n# CREATOR: dynslam {m.resolution:.3f} m/pix\n{width} {height}\n255\n"
    write_bytes(pgm, header.encode("ascii") + _pixels(m.classes).tobytes())
    x, y, yaw = m.origin
    write_text(
        yaml_path,
        f"image: {pgm.name}\n"
        f"resolution: {m.resolution!r}\n"
        f"origin: [{x!r}, {y!r}, {yaw!r}]\n"
        "negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
        "mode: trinary\n",
    )
    return pgm, yaml_path


def _yaml_fields(path: Path) -> dict[str, tuple[Any, int]]:
    """The top-level fields of a map_server YAML file, each with the line it is on.

    Parsed by PyYAML (safe loader), so any YAML map_server takes loads: plain or quoted
    scalars, flow (``{image: m.pgm, ...}``, ``[x, y, yaw]``) and block styles, lists over
    several lines, comments, a ``---`` document start.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise DynslamError(f"{path}: cannot read map file: {e.strerror}") from e
    except UnicodeDecodeError as e:
        raise LogFormatError(path, None, f"not UTF-8 text ({e.reason})") from None
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            raise LogFormatError(path, None, "empty map file: no fields")
        if not isinstance(node, yaml.MappingNode):
            kind = type(node).__name__.removesuffix("Node").lower()
            raise LogFormatError(
                path, node.start_mark.line + 1, f"expected 'key: value' fields, got a {kind}"
            )
        out: dict[str, tuple[Any, int]] = {}
        for key_node, value_node in node.value:
            line = key_node.start_mark.line + 1
            key = loader.construct_object(key_node, deep=True)
            if not isinstance(key, str):
                raise LogFormatError(path, line, f"field name {key!r} is not text")
            if key in out:
                raise LogFormatError(path, line, f"field {key!r} given twice")
            out[key] = (loader.construct_object(value_node, deep=True), line)
        return out
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line_number = mark.line + 1 if mark is not None else None
        context = e.context or ""
        if context and e.context_mark is not None and e.context_mark is not mark:
            context += f" (from line {e.context_mark.line + 1})"
        problem = ", ".join(p for p in (context, e.problem) if p)
        raise LogFormatError(path, line_number, f"not valid YAML: {problem}") from None
    except yaml.YAMLError as e:
        raise LogFormatError(path, None, f"not valid YAML: {e}") from None
    finally:
        loader.dispose()


def _real(value: Any) -> float:
    """``value`` as a float: a YAML number, or text a C++ ``double`` reads (PyYAML reads
    ``1e-3`` as text, yaml-cpp as a number); raises ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ValueError(value)
    return float(value)


def _number(path: Path, fields: dict[str, tuple[Any, int]], key: str) -> float:
    if key not in fields:
        raise LogFormatError(path, None, f"missing required field {key!r}")
    value, line = fields[key]
    try:
        number = _real(value)
    except ValueError:
        raise LogFormatError(path, line, f"{key}: expected a number, got {value!r}") from None
    if not np.isfinite(number):
        raise LogFormatError(path, line, f"{key}: not finite: {value!r}")
    return number


def _read_image(path: Path, mode: str) -> tuple[np.ndarray, np.ndarray | None]:
    """The grey level (0..255, float64, image row 0 first: the top) of every pixel of the map
    image at ``path``, and its alpha (0..255) or None, read by Pillow.

    As map_server does: the grey of a colour pixel is the mean of its colour channels (alpha
    excluded, except in ``trinary`` mode, where ROS 1's map_server averages it in too); 16-bit
    images are scaled to 0..255; palette and 1-bit images are expanded.
    """
    try:
        with Image.open(path) as opened:
            opened.load()
            image: Image.Image = opened
            if image.mode == "P":
                image = image.convert("RGBA" if "transparency" in image.info else "RGB")
            elif image.mode == "1":
                image = image.convert("L")
            elif image.mode in ("CMYK", "YCbCr", "LAB", "HSV"):
                image = image.convert("RGB")
            elif image.mode == "PA":
                image = image.convert("RGBA")
            data = np.asarray(image)
            bands = image.getbands()
    except FileNotFoundError:
        raise LogFormatError(path, None, "no such file") from None
    except UnidentifiedImageError:
        raise LogFormatError(
            path, None, "not an image Pillow reads (PGM, PNG, BMP, ... expected)"
        ) from None
    except (OSError, ValueError, SyntaxError) as e:
        raise LogFormatError(path, None, f"cannot read the map image: {e}") from None
    if data.ndim == 2:
        data = data[:, :, None]
    values = data.astype(np.float64)
    if image.mode.startswith("I") or data.dtype.itemsize > 1:
        # 16-bit grey (PGM maxval > 255, 16-bit PNG): scale to 8 bits.
        values = values * (255.0 / 65535.0)
    if data.shape[0] == 0 or data.shape[1] == 0:
        raise LogFormatError(path, None, f"the map image is empty ({data.shape[1]}x{data.shape[0]})")
    alpha = None
    if bands and bands[-1] == "A" and len(bands) > 1:
        alpha = values[:, :, -1]
        colour = values if mode == "trinary" else values[:, :, :-1]
    else:
        colour = values
    return colour.mean(axis=2), alpha


def read_ros_map(yaml_path: str | Path) -> MapArrays:
    """Read a ROS ``map_server`` map (YAML + image): ``(classes, resolution, origin)``, classes
    (height, width) int8 with row 0 at the bottom (int16 for ``mode: raw``)."""
    path = Path(yaml_path)
    fields = _yaml_fields(path)
    if "image" not in fields:
        raise LogFormatError(path, None, "missing required field 'image'")
    image, image_line = fields["image"]
    if not isinstance(image, str) or not image.strip():
        raise LogFormatError(path, image_line, f"image: expected a file name, got {image!r}")
    resolution = _number(path, fields, "resolution")
    if resolution <= 0:
        raise LogFormatError(
            path, fields["resolution"][1], f"resolution: must be > 0, got {resolution}"
        )
    if "origin" not in fields:
        raise LogFormatError(path, None, "missing required field 'origin'")
    origin_raw, origin_line = fields["origin"]
    try:
        if not isinstance(origin_raw, list) or len(origin_raw) != 3:
            raise ValueError
        origin = tuple(_real(v) for v in origin_raw)
        if not all(np.isfinite(origin)):
            raise ValueError
    except ValueError:
        raise LogFormatError(
            path, origin_line, f"origin: expected [x, y, yaw] of finite numbers, got {origin_raw!r}"
        ) from None
    occ = _number(path, fields, "occupied_thresh")
    free = _number(path, fields, "free_thresh")
    if not 0.0 <= free <= occ <= 1.0:
        raise LogFormatError(
            path,
            fields["free_thresh"][1],
            f"free_thresh ({free}) and occupied_thresh ({occ}) must satisfy "
            "0 <= free <= occupied <= 1",
        )
    negate_value = _number(path, fields, "negate")
    if negate_value not in (0.0, 1.0):
        raise LogFormatError(
            path, fields["negate"][1], f"negate: expected 0 or 1, got {fields['negate'][0]!r}"
        )
    mode, mode_line = fields.get("mode", ("trinary", None))
    if mode not in ("trinary", "scale", "raw"):
        raise LogFormatError(path, mode_line, f"mode: expected trinary, scale or raw, got {mode!r}")
    image_path = Path(image.strip())
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    if not image_path.is_file():
        raise LogFormatError(path, image_line, f"image: {image_path} does not exist")
    grey, alpha = _read_image(image_path, mode)
    grey = grey[::-1]  # row 0 at the bottom
    if mode == "raw":
        classes: np.ndarray = np.rint(grey).astype(np.int16)
    else:
        p = grey / 255.0 if negate_value == 1.0 else (255.0 - grey) / 255.0
        if mode == "trinary":
            classes = np.full(p.shape, -1, dtype=np.int8)
        else:
            span = occ - free
            ratio = np.clip((p - free) / span, 0.0, 1.0) if span > 0 else np.zeros_like(p)
            classes = (99 * ratio).astype(np.int8, casting="unsafe")
            if alpha is not None:
                # map_server: a pixel that is not opaque is unknown in scale mode.
                classes[alpha[::-1] < 255] = -1
        opaque = np.ones(p.shape, dtype=bool) if alpha is None or mode == "trinary" else alpha[::-1] >= 255
        classes[(p > occ) & opaque] = 100
        classes[(p < free) & opaque] = 0
    return MapArrays(np.ascontiguousarray(classes), resolution, (origin[0], origin[1], origin[2]))


# --------------------------------------------------------------------------------------------
# IEEE 1873-2015 XML
# --------------------------------------------------------------------------------------------


@dataclass
class IEEE1873Map:
    """A grid map read from an IEEE 1873-2015 XML file."""

    #: (num_cells_y, num_cells_x) cell values, row 0 at the offset (bottom): -1 unknown,
    #: 0..100 occupancy in percent (whatever the palette declares, for foreign files).
    values: np.ndarray
    #: Metres per cell.
    resolution: float
    #: (offset_x, offset_y, theta): pose of the lower-left corner of cell (0, 0).
    origin: tuple[float, float, float]
    #: The ``id`` attribute of ``<grid_map>``.
    map_id: str = ""
    #: ``mdr_version`` attribute.
    mdr_version: str = ""
    #: The text of each ``<metadata>`` child (``authors`` as a list).
    metadata: dict[str, Any] = field(default_factory=dict)
    #: The palette: (value_start, value_end, meaning) per element.
    palette: list[tuple[int, int, str]] = field(default_factory=list)

    def classes(self, occupied: int = 65, free: int = 35) -> np.ndarray:
        """ROS classes: 100 if value > ``occupied``, 0 if 0 <= value < ``free``, else -1."""
        v = self.values
        out = np.full(v.shape, -1, dtype=np.int8)
        out[v > occupied] = 100
        out[(v >= 0) & (v < free)] = 0
        return out

    def as_arrays(self) -> MapArrays:
        """The map as :class:`MapArrays` (values kept as the classes)."""
        return MapArrays(self.values.astype(np.int8), self.resolution, self.origin)


def _ieee_values(grid_or_arrays: Any) -> tuple[np.ndarray, float, tuple[float, float, float]]:
    obj = grid_or_arrays
    if hasattr(obj, "probabilities") and hasattr(obj, "log_odds"):
        p = np.asarray(obj.probabilities())
        lo = np.asarray(obj.log_odds())
        if p.ndim != 2 or p.size == 0:
            raise DynslamError(f"the grid is empty (shape {p.shape}); integrate scans first")
        values = np.rint(p * 100).astype(np.int16)
        values[lo == 0] = -1
        x, y = obj.origin
        return values, float(obj.resolution), (float(x), float(y), 0.0)
    m = map_arrays(obj)
    return m.classes.astype(np.int16), m.resolution, m.origin


def write_ieee1873(
    path: str | Path,
    grid_or_arrays: Any,
    *,
    map_id: str = "GridMap",
    authors: tuple[str, ...] = ("dynslam",),
    description: str = "Occupancy grid map built by dynslam.",
    map_location: str = "",
    license: str = "",
    copyright_owner: str = "",
    created: _dt.datetime | None = None,
) -> Path:
    """Write a grid map as IEEE 1873-2015 XML (the structure of the module docstring).

    From a grid, cell values are the occupancy probability in percent (0..100) and -1 for cells
    never observed; from :class:`MapArrays`, the classes as given.
    """
    values, resolution, origin = _ieee_values(grid_or_arrays)
    height, width = values.shape
    stamp = (created or _dt.datetime.now(_dt.timezone.utc)).replace(microsecond=0).isoformat()
    x, y, theta = origin

    def text(tag: str, value: str) -> str:
        return f"    <{tag}>{escape(value)}</{tag}>\n"

    head = [
        "<?xml version='1.0' encoding='UTF-8'?>\n",
        f"<grid_map id={quoteattr(map_id)} mdr_version={quoteattr(MDR_VERSION)} "
        f"num_cells_x=\"{width}\" num_cells_y=\"{height}\" resolution=\"{resolution!r}\">\n",
        "  <metadata>\n",
        "    <authors>\n",
        *(f"      <author>{escape(a)}</author>\n" for a in authors),
        "    </authors>\n",
        text("license", license),
        text("copyright_owner", copyright_owner),
        text("description", description),
        text("map_location", map_location),
        text("creation_date", stamp),
        text("last_modified", stamp),
        "  </metadata>\n",
        f"  <offset offset_x=\"{x!r}\" offset_y=\"{y!r}\" theta=\"{theta!r}\"/>\n",
        "  <palette_elements>\n",
        '    <palette value_start="0" value_end="100" meaning="Occupancy probability in percent: '
        '0 certainly free, 100 certainly occupied."/>\n',
        '    <palette value_start="-1" value_end="-1" meaning="Unknown: never observed."/>\n',
        "  </palette_elements>\n",
        "  <cells>\n",
    ]
    path = Path(path)
    with replacing(path) as partial, _open_xml(partial, path, "wt") as out:
        out.write("".join(head))
        # Row by row: memory stays one row of text whatever the map's size.
        for j in range(height):
            out.write(
                "".join(
                    f'    <cell x="{i}" y="{j}" value="{v}"/>\n'
                    for i, v in enumerate(values[j].tolist())
                )
            )
        out.write("  </cells>\n</grid_map>\n")
    return path


def _open_xml(file: Path, name: Path, mode: str) -> Any:
    """``file`` opened as UTF-8 text, through gzip when ``name`` ends in ``.gz``."""
    if name.name.endswith(".gz"):
        # mtime=0: the same map gives the same bytes.
        raw = gzip.GzipFile(file, mode.replace("t", "b"), compresslevel=6, mtime=0)
        return _io.TextIOWrapper(raw, encoding="utf-8")
    return open(file, mode, encoding="utf-8")


def _attr_number(path: Path, elem: ET.Element, where: str, name: str, kind: type) -> Any:
    raw = elem.get(name)
    if raw is None:
        raise LogFormatError(path, None, f"<{where}>: missing attribute {name!r}")
    try:
        value = kind(raw.strip())
    except ValueError:
        kind_name = "an integer" if kind is int else "a number"
        raise LogFormatError(
            path, None, f"<{where}> {name}={raw!r}: expected {kind_name}"
        ) from None
    if kind is float and not np.isfinite(value):
        raise LogFormatError(path, None, f"<{where}> {name}={raw!r}: not finite")
    return value


def read_ieee1873(path: str | Path) -> IEEE1873Map:
    """Read and validate an IEEE 1873-2015 XML grid map (the structure of the module docstring)."""
    path = Path(path)
    try:
        with open(path, "rb") as stream:
            gzipped = stream.read(2) == b"\x1f\x8b"
        with gzip.open(path, "rb") if gzipped else open(path, "rb") as source:
            root = ET.parse(source).getroot()
    except (gzip.BadGzipFile, EOFError, zlib.error) as e:
        raise LogFormatError(path, None, f"damaged gzip file: {e}") from None
    except OSError as e:
        raise DynslamError(f"{path}: cannot read map file: {e.strerror}") from e
    except ET.ParseError as e:
        line = e.position[0] if e.position else None
        raise LogFormatError(path, line, f"not well-formed XML: {e}") from None
    if root.tag != "grid_map":
        raise LogFormatError(path, None, f"root element is <{root.tag}>, expected <grid_map>")
    width = _attr_number(path, root, "grid_map", "num_cells_x", int)
    height = _attr_number(path, root, "grid_map", "num_cells_y", int)
    resolution = _attr_number(path, root, "grid_map", "resolution", float)
    if width < 1 or height < 1:
        raise LogFormatError(
            path,
            None,
            f"<grid_map>: num_cells_x and num_cells_y must be >= 1, got {width}, {height}",
        )
    if resolution <= 0:
        raise LogFormatError(path, None, f"<grid_map> resolution={resolution}: must be > 0")

    metadata: dict[str, Any] = {}
    meta = root.find("metadata")
    if meta is None:
        raise LogFormatError(path, None, "<grid_map>: missing element <metadata>")
    for child in meta:
        if child.tag == "authors":
            metadata["authors"] = [(a.text or "").strip() for a in child.findall("author")]
        else:
            metadata[child.tag] = (child.text or "").strip()

    offset = root.find("offset")
    if offset is None:
        raise LogFormatError(path, None, "<grid_map>: missing element <offset>")
    origin = (
        _attr_number(path, offset, "offset", "offset_x", float),
        _attr_number(path, offset, "offset", "offset_y", float),
        _attr_number(path, offset, "offset", "theta", float),
    )

    palette: list[tuple[int, int, str]] = []
    pal = root.find("palette_elements")
    if pal is not None:
        for p in pal.findall("palette"):
            start = _attr_number(path, p, "palette", "value_start", int)
            end = start
            if p.get("value_end") is not None:
                end = _attr_number(path, p, "palette", "value_end", int)
            if end < start:
                raise LogFormatError(path, None, f"<palette> value_start={start} > value_end={end}")
            palette.append((start, end, p.get("meaning", "")))

    cells = root.find("cells")
    if cells is None:
        raise LogFormatError(path, None, "<grid_map>: missing element <cells>")
    cell_elems = cells.findall("cell")
    expected = width * height
    if len(cell_elems) != expected:
        raise LogFormatError(
            path,
            None,
            f"<cells>: {len(cell_elems)} <cell> elements, but num_cells_x × num_cells_y = "
            f"{width} × {height} = {expected}",
        )
    xs = np.empty(expected, dtype=np.int64)
    ys = np.empty(expected, dtype=np.int64)
    vs = np.empty(expected, dtype=np.int64)
    for n, c in enumerate(cell_elems):
        try:
            xs[n] = int(c.attrib["x"])
            ys[n] = int(c.attrib["y"])
            vs[n] = int(c.attrib["value"])
        except KeyError as e:
            raise LogFormatError(
                path, None, f"<cell> number {n}: missing attribute {e.args[0]!r}"
            ) from None
        except ValueError:
            raise LogFormatError(
                path, None, f"<cell> number {n} {dict(c.attrib)}: x, y and value must be integers"
            ) from None
    bad = np.flatnonzero((xs < 0) | (xs >= width) | (ys < 0) | (ys >= height))
    if bad.size:
        n = int(bad[0])
        raise LogFormatError(
            path,
            None,
            f"<cell> number {n} (x={xs[n]}, y={ys[n]}): outside the {width} × {height} grid",
        )
    flat = ys * width + xs
    seen = np.zeros(expected, dtype=bool)
    seen[flat] = True
    if not seen.all():
        missing = int(np.flatnonzero(~seen)[0])
        raise LogFormatError(
            path,
            None,
            f"<cells>: cell x={missing % width}, y={missing // width} is missing "
            "(another is given twice)",
        )
    if palette:
        ok = np.zeros(expected, dtype=bool)
        for start, end, _ in palette:
            ok |= (vs >= start) & (vs <= end)
        if not ok.all():
            n = int(np.flatnonzero(~ok)[0])
            raise LogFormatError(
                path,
                None,
                f"<cell> x={xs[n]} y={ys[n]}: value {vs[n]} lies in no <palette> element",
            )
    values = np.empty(expected, dtype=np.int64)
    values[flat] = vs
    dtype = np.int8 if values.min() >= -128 and values.max() <= 127 else np.int64
    return IEEE1873Map(
        values=values.reshape(height, width).astype(dtype),
        resolution=resolution,
        origin=origin,
        map_id=root.get("id", ""),
        mdr_version=root.get("mdr_version", ""),
        metadata=metadata,
        palette=palette,
    )


# --------------------------------------------------------------------------------------------
# PNG
# --------------------------------------------------------------------------------------------


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def write_png(path: str | Path, grid_or_arrays: Any, *, scale: int = 1) -> Path:
    """Write the map as an 8-bit grayscale PNG (PGM colours, +y up); ``scale`` repeats each cell
    ``scale × scale`` pixels."""
    m = map_arrays(grid_or_arrays)
    if not (isinstance(scale, int) and scale >= 1):
        raise DynslamError(f"scale must be an integer >= 1, got {scale!r}")
    pix = _pixels(m.classes)
    if scale > 1:
        pix = np.repeat(np.repeat(pix, scale, axis=0), scale, axis=1)
    height, width = pix.shape
    # Filter type 0 (None) before every row.
    raw = np.hstack([np.zeros((height, 1), dtype=np.uint8), pix]).tobytes()
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    png = (
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", ihdr)
        + _png_chunk(b"IDAT", zlib.compress(raw, 9))
        + _png_chunk(b"IEND", b"")
    )
    return write_bytes(path, png)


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
