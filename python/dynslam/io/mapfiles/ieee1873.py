"""IEEE 1873-2015 (Robot Map Data Representation for Navigation) XML grid maps.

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


Every writer writes a temporary file beside its output and renames it over the output once
complete (:func:`dynslam.io.outputs.replacing`): a full disk leaves the previous map as it was, and
the error names the file.
"""

from __future__ import annotations

import datetime as _dt
import gzip
import io as _io
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.mapfiles.arrays import MapArrays, map_arrays
from dynslam.io.outputs import replacing

__all__ = ["MDR_VERSION", "IEEE1873Map", "read_ieee1873", "write_ieee1873"]

#: Value of the ``mdr_version`` attribute of the IEEE 1873 files we write.
MDR_VERSION = "IEEE Std 1873-2015"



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
