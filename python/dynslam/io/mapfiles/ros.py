"""ROS ``map_server`` maps: PGM + YAML, as ``map_saver`` writes and ``map_server`` reads.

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


Every writer writes a temporary file beside its output and renames it over the output once
complete (:func:`dynslam.io.outputs.replacing`): a full disk leaves the previous map as it was, and
the error names the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.mapfiles.arrays import MapArrays, map_arrays, map_pixels
from dynslam.io.outputs import replacing, write_bytes, write_text

__all__ = ["FREE_THRESH", "OCCUPIED_THRESH", "read_ros_map", "write_ros_map"]

#: The thresholds :func:`write_ros_map` puts in the YAML (the map_server wiki's example values).
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196


def write_ros_map(prefix: str | Path, grid_or_arrays: Any) -> tuple[Path, Path]:
    """Write ``PREFIX.pgm`` and ``PREFIX.yaml`` (ROS ``map_server`` format); returns both paths."""
    m = map_arrays(grid_or_arrays)
    prefix = Path(prefix)
    pgm = prefix.with_name(prefix.name + ".pgm")
    yaml_path = prefix.with_name(prefix.name + ".yaml")
    height, width = m.classes.shape
    header = f"P5\n# CREATOR: dynslam {m.resolution:.3f} m/pix\n{width} {height}\n255\n"
    write_bytes(pgm, header.encode("ascii") + map_pixels(m.classes).tobytes())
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
