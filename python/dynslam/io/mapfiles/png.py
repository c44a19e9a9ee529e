"""PNG pictures of a map.

:func:`write_png` writes an 8-bit grayscale PNG with the PGM's colours, north (+y) at the top,
with :mod:`zlib` and :mod:`struct` only.


Every writer writes a temporary file beside its output and renames it over the output once
complete (:func:`dynslam.io.outputs.replacing`): a full disk leaves the previous map as it was, and
the error names the file.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from dynslam.errors import DynslamError
from dynslam.io.mapfiles.arrays import map_arrays, map_pixels
from dynslam.io.outputs import write_bytes

__all__ = ["write_png"]

def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def write_png(path: str | Path, grid_or_arrays: Any, *, scale: int = 1) -> Path:
    """Write the map as an 8-bit grayscale PNG (PGM colours, +y up); ``scale`` repeats each cell
    ``scale × scale`` pixels."""
    m = map_arrays(grid_or_arrays)
    if not (isinstance(scale, int) and scale >= 1):
        raise DynslamError(f"scale must be an integer >= 1, got {scale!r}")
    pix = map_pixels(m.classes)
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
