"""Occupancy grids from the simulator, and the map files of dynslam.io.mapfiles (PGM/YAML, IEEE 1873,
PNG)."""

from __future__ import annotations

import json
import struct
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from dynslam import _core, sim
from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.mapfiles import (
    FREE_PIXEL,
    OCCUPIED_PIXEL,
    UNKNOWN_PIXEL,
    MapArrays,
    read_ieee1873,
    read_ros_map,
    write_ieee1873,
    write_png,
    write_ros_map,
)

# --------------------------------------------------------------------------------------------
# The world's static structure, from the scenario spec
# --------------------------------------------------------------------------------------------


def _segments(spec: dict) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Every static edge of the world: walls, box sides (circles are handled apart)."""
    segs = []
    for wall in spec["walls"]:
        pts = [tuple(p) for p in wall["points"]]
        segs += list(zip(pts[:-1], pts[1:]))
        if wall["closed"]:
            segs.append((pts[-1], pts[0]))
    for box in spec["boxes"]:
        (cx, cy), (sx, sy) = box["center"], box["size"]
        th = np.radians(box["angle_deg"])
        c, s = np.cos(th), np.sin(th)
        corners = [
            (cx + c * u - s * v, cy + s * u + c * v)
            for u, v in [(-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2), (-sx / 2, sy / 2)]
        ]
        segs += [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    return segs


def static_distance(spec: dict, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest static structure of the world."""
    d = np.full(np.shape(px), np.inf)
    for (ax, ay), (bx, by) in _segments(spec):
        dx, dy = bx - ax, by - ay
        t = np.clip(((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        d = np.minimum(d, np.hypot(px - (ax + t * dx), py - (ay + t * dy)))
    for circle in spec["circles"]:
        (cx, cy), r = circle["center"], circle["radius"]
        d = np.minimum(d, np.abs(np.hypot(px - cx, py - cy) - r))
    return d


def cell_centres(grid: _core.OccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
    """World x and y of every cell centre, shaped like the grid (row 0 at the bottom)."""
    ys, xs = np.indices(grid.shape)
    ox, oy = grid.origin
    return ox + (xs + 0.5) * grid.resolution, oy + (ys + 0.5) * grid.resolution


def build(scenario: str, exclude_movers: bool = False, **grid_options: object):
    """A grid from every scan of ``scenario`` at the exact laser poses; also the spec, poses and
    the time each integrate took."""
    s = sim.load_simulator(scenario, 0, noise="ideal")
    spec = json.loads(s.spec_json())
    grid = _core.OccupancyGrid(0.05, **grid_options)
    poses, times = [], []
    for scan, truth in sim.iter_scans(s):
        exclude = truth.labels >= 0 if exclude_movers else None
        t0 = time.perf_counter()
        grid.integrate(scan.ranges, scan.angles, scan.pose, scan.range_min, scan.range_max, exclude)
        times.append(time.perf_counter() - t0)
        poses.append(np.asarray(scan.pose))
    return grid, spec, np.array(poses), np.array(times)


@pytest.fixture(scope="module")
def static_run():
    return build("static-scene")


@pytest.fixture(scope="module")
def static_grid(static_run) -> _core.OccupancyGrid:
    return static_run[0]


# --------------------------------------------------------------------------------------------
# The grid against the world
# --------------------------------------------------------------------------------------------


def test_walls_are_occupied_where_the_world_has_them(static_run) -> None:
    grid, spec, _, times = static_run
    classes = grid.classify()
    occupied = classes == 100
    assert grid.shape == classes.shape == grid.probabilities().shape == grid.log_odds().shape
    # Every occupied cell lies on a wall, box or post (noise is 1 cm, cells 5 cm).
    px, py = cell_centres(grid)
    dist = static_distance(spec, px[occupied], py[occupied])
    assert occupied.sum() > 1500
    assert dist.max() < 0.1, f"an occupied cell {dist.max():.3f} m from any structure"

    # Along each hall wall, the share of points with an occupied cell within one cell.
    def coverage(a, b) -> float:
        n = int(np.hypot(b[0] - a[0], b[1] - a[1]) / 0.05)
        hits = []
        for t in (np.arange(n) + 0.5) / n:
            cell = grid.world_to_cell(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
            assert cell is not None
            ix, iy = cell
            hits.append(occupied[max(iy - 1, 0) : iy + 2, max(ix - 1, 0) : ix + 2].any())
        return float(np.mean(hits))

    hall = spec["walls"][0]["points"]
    sides = [coverage(hall[i], hall[(i + 1) % 4]) for i in range(4)]
    # The bottom wall faces the whole drive; the top one is partly hidden behind the boxes.
    assert sides[0] > 0.95, sides
    assert min(sides) > 0.3, sides
    assert np.mean(sides) > 0.7, sides
    print(f"\nhall wall coverage (bottom, right, top, left): {np.round(sides, 3).tolist()}")
    print(f"integrate: median {np.median(times) * 1e6:.0f} us per 720-beam scan")


def test_free_space_inside(static_run) -> None:
    grid, spec, poses, _ = static_run
    classes = grid.classify()
    # The cells the sensor drove through are free.
    for x, y, _ in poses:
        ix, iy = grid.world_to_cell(x, y)
        assert classes[iy, ix] == 0, (x, y)
    # Open floor (30 cm or more from any structure, inside the hall): no occupied cell, and
    # most of it seen free (the rest is in the shadow of boxes and posts).
    px, py = cell_centres(grid)
    open_floor = (np.abs(px) < 15) & (np.abs(py) < 10) & (static_distance(spec, px, py) > 0.3)
    assert (classes[open_floor] == 100).sum() == 0
    assert (classes[open_floor] == 0).mean() > 0.7


def test_grid_api(static_grid: _core.OccupancyGrid) -> None:
    g = static_grid
    h, w = g.shape
    assert (g.height, g.width) == (h, w) and g.resolution == 0.05 and not g.fixed
    assert g.scans == 100
    ox, oy = g.origin
    # The grid covers the hall (30 m x 20 m) and the origin is on the cell lattice.
    assert ox <= -15 and oy <= -10 and ox + w * 0.05 >= 15 and oy + h * 0.05 >= 10
    assert abs(ox / 0.05 - round(ox / 0.05)) < 1e-9
    assert g.world_to_cell(ox + 0.01, oy + 0.01) == (0, 0)
    assert g.world_to_cell(ox - 0.01, oy) is None
    cx, cy = g.cell_to_world(7, 3)
    assert (cx, cy) == pytest.approx((ox + 7.5 * 0.05, oy + 3.5 * 0.05))
    assert g.world_to_cell(cx, cy) == (7, 3)
    p = g.probabilities()
    assert np.isfinite(p).all() and p.min() >= 0 and p.max() <= 1
    assert set(np.unique(g.classify()).tolist()) == {-1, 0, 100}
    lo = g.log_odds()
    assert lo.dtype == np.float32 and lo.min() >= -5 and lo.max() <= 5
    # Probabilities and classes agree with the documented thresholds.
    c = g.classify()
    assert (p[c == 100] > 0.65).all() and (p[c == 0] < 0.35).all()
    assert g.config()["log_odds_hit"] == pytest.approx(np.log(0.7 / 0.3))
    assert "OccupancyGrid(" in repr(g)


def test_fixed_bounds_and_argument_errors() -> None:
    g = _core.OccupancyGrid(0.1, bounds=(-1.0, -1.0, 1.0, 1.0))
    assert g.shape == (20, 20) and g.fixed and g.origin == (-1.0, -1.0)
    out = g.integrate(np.array([5.0]), np.array([0.0]), [0.05, 0.05, 0.0], 0.1, 30.0)
    assert out["hits"] == 0 and out["cells_updated"] == 10  # the beam leaves the box
    assert g.shape == (20, 20)
    with pytest.raises(DynslamError, match="exclude"):
        g.integrate(np.ones(3), np.zeros(3), [0, 0, 0], 0.1, 30.0, np.array([True]))
    with pytest.raises(DynslamError, match="angles"):
        g.integrate(np.ones(3), np.zeros(2), [0, 0, 0], 0.1, 30.0)
    with pytest.raises(DynslamError, match="pose"):
        g.integrate(np.ones(1), np.zeros(1), [0, 0], 0.1, 30.0)
    with pytest.raises(DynslamError, match="pose.y"):
        g.integrate(np.ones(1), np.zeros(1), [0, float("nan"), 0], 0.1, 30.0)
    with pytest.raises(DynslamError, match="grid.resolution"):
        _core.OccupancyGrid(0.0)
    with pytest.raises(DynslamError, match="grid.clamp_max"):
        _core.OccupancyGrid(clamp_max=-1.0)
    with pytest.raises(DynslamError, match="bounds"):
        _core.OccupancyGrid(bounds=(0.0, 0.0, -1.0, 1.0))
    with pytest.raises(DynslamError, match="bounds"):
        _core.OccupancyGrid(bounds=(0.0, 0.0, 1.0))
    g.clear()
    assert (g.log_odds() == 0).all() and g.scans == 0


def test_excluded_beams_clear_but_never_mark() -> None:
    g = _core.OccupancyGrid(0.1, free_stop=0.0)
    r, a = np.array([1.0, 1.0]), np.array([0.0, np.pi / 2])
    out = g.integrate(r, a, [0.05, 0.05, 0.0], 0.1, 30.0, np.array([True, False]))
    assert (out["hits"], out["excluded"]) == (1, 1)
    lo = g.log_odds()
    ix, iy = g.world_to_cell(1.05, 0.05)
    assert lo[iy, ix] == 0.0  # the person's cell: untouched
    assert lo[iy, ix - 1] < 0  # the space before it: cleared
    jx, jy = g.world_to_cell(0.05, 1.05)
    assert lo[jy, jx] > 0  # the other beam's wall


# --------------------------------------------------------------------------------------------
# Movers: exclusion masks from the simulator's truth
# --------------------------------------------------------------------------------------------


def _ghosts(scenario: str, exclude_movers: bool) -> tuple[int, int, int]:
    """Occupied cells no static structure explains (more than 15 cm from any): summed over the
    scans (cell-scans), the distinct cells ever so, and the count in the final map."""
    s = sim.load_simulator(scenario, 0, noise="ideal")
    spec = json.loads(s.spec_json())
    grid = _core.OccupancyGrid(0.05, bounds=(-16.0, -11.0, 16.0, 11.0))
    px, py = cell_centres(grid)
    unexplained = static_distance(spec, px, py) > 0.15
    ever = np.zeros(grid.shape, dtype=bool)
    total = 0
    for scan, truth in sim.iter_scans(s):
        exclude = truth.labels >= 0 if exclude_movers else None
        grid.integrate(scan.ranges, scan.angles, scan.pose, scan.range_min, scan.range_max, exclude)
        ghost = (grid.classify() == 100) & unexplained
        total += int(ghost.sum())
        ever |= ghost
    return total, int(ever.sum()), int(ghost.sum())


def test_excluding_movers_removes_their_ghost_cells() -> None:
    with_movers = _ghosts("busy-hall", exclude_movers=False)
    excluded = _ghosts("busy-hall", exclude_movers=True)
    print(
        "\nbusy-hall ghost cells (cell-scans, distinct, final): "
        f"without exclusion {with_movers}, with exclusion {excluded}"
    )
    # Without exclusion the walkers, the cart and the standing person leave occupied cells
    # (the standing one for good); with the truth's masks there are (almost) none.
    assert with_movers[0] > 500 and with_movers[1] > 20 and with_movers[2] > 3
    assert excluded[0] <= 0.05 * with_movers[0]
    assert excluded[1] <= 0.1 * with_movers[1]
    assert excluded[2] == 0


# --------------------------------------------------------------------------------------------
# ROS map_server: PGM + YAML
# --------------------------------------------------------------------------------------------


def _pgm_pixels(path: Path) -> tuple[int, int, np.ndarray]:
    data = path.read_bytes()
    assert data.startswith(b"P5\n")
    lines = data.split(b"\n", 4)
    assert lines[1].startswith(b"#")
    width, height = map(int, lines[2].split())
    assert lines[3] == b"255"
    return width, height, np.frombuffer(lines[4], dtype=np.uint8).reshape(height, width)


def test_ros_map_round_trip(static_grid: _core.OccupancyGrid, tmp_path: Path) -> None:
    pgm, yaml = write_ros_map(tmp_path / "hall", static_grid)
    assert (pgm.name, yaml.name) == ("hall.pgm", "hall.yaml")
    text = yaml.read_text()
    for line in (
        "image: hall.pgm",
        "negate: 0",
        "occupied_thresh: 0.65",
        "free_thresh: 0.196",
        "mode: trinary",
    ):
        assert line in text.splitlines()
    width, height, pix = _pgm_pixels(pgm)
    classes = static_grid.classify()
    assert (height, width) == classes.shape
    assert set(np.unique(pix).tolist()) == {OCCUPIED_PIXEL, UNKNOWN_PIXEL, FREE_PIXEL}
    # Image row 0 is the top of the map.
    np.testing.assert_array_equal(pix[0] == OCCUPIED_PIXEL, classes[-1] == 100)
    np.testing.assert_array_equal(pix[::-1] == FREE_PIXEL, classes == 0)
    back = read_ros_map(yaml)
    np.testing.assert_array_equal(back.classes, classes)
    assert back.resolution == static_grid.resolution
    assert back.origin == (*static_grid.origin, 0.0)
    _, resolution, origin = back  # a plain triple too
    assert resolution == 0.05 and origin[:2] == static_grid.origin


def _small() -> MapArrays:
    classes = np.array([[100, 0, -1, 0], [0, 0, 100, -1], [-1, 100, 0, 0]], dtype=np.int8)
    return MapArrays(classes, 0.1, (-1.5, 2.0, 0.25))


def test_ros_map_reader_variants(tmp_path: Path) -> None:
    m = _small()
    pgm, yaml = write_ros_map(tmp_path / "m", m)
    _, _, pix = _pgm_pixels(pgm)
    # The same image as ASCII P2 with comments in the header, in another directory, by an
    # absolute path, block-list origin.
    sub = tmp_path / "sub"
    sub.mkdir()
    body = "\n".join(" ".join(str(v) for v in row) for row in pix)
    (sub / "m2.pgm").write_text(f"P2\n# made by hand\n4 # width\n3\n# maxval next\n255\n{body}\n")
    (tmp_path / "m2.yaml").write_text(
        f"# a map\nimage: '{sub / 'm2.pgm'}'\nresolution: 0.1\n"
        "origin:\n  - -1.5\n  - 2.0\n  - 0.25\n"
        "occupied_thresh: 0.65  # comment\nfree_thresh: 0.196\nnegate: 0\n"
    )
    back = read_ros_map(tmp_path / "m2.yaml")
    np.testing.assert_array_equal(back.classes, m.classes)
    assert back.origin == (-1.5, 2.0, 0.25)
    # maxval 15: values scale to 0..255.
    scaled = np.rint(pix / 255 * 15).astype(int)
    (tmp_path / "m3.pgm").write_bytes(b"P5 4 3 15\n" + scaled.astype(np.uint8).tobytes())
    text = yaml.read_text()
    (tmp_path / "m3.yaml").write_text(text.replace("m.pgm", "m3.pgm"))
    np.testing.assert_array_equal(read_ros_map(tmp_path / "m3.yaml").classes, m.classes)
    # negate: 1 swaps black and white; unknown (205 -> p = 0.804) becomes occupied.
    (tmp_path / "neg.yaml").write_text(text.replace("negate: 0", "negate: 1"))
    neg = read_ros_map(tmp_path / "neg.yaml").classes
    np.testing.assert_array_equal(neg == 0, m.classes == 100)
    np.testing.assert_array_equal(neg == 100, m.classes != 100)
    # raw gives the pixel values; scale gives 0..100.
    text_no_mode = text.replace("mode: trinary\n", "")
    (tmp_path / "raw.yaml").write_text(text_no_mode + "mode: raw\n")
    np.testing.assert_array_equal(read_ros_map(tmp_path / "raw.yaml").classes, pix[::-1])
    (tmp_path / "scale.yaml").write_text(text_no_mode + "mode: scale\n")
    sc = read_ros_map(tmp_path / "scale.yaml").classes
    assert set(np.unique(sc).tolist()) <= set(range(0, 101))
    np.testing.assert_array_equal(sc == 100, m.classes == 100)
    # Without an alpha channel scale cannot say unknown: 205 (p = 0.196) is just above free.
    np.testing.assert_array_equal(sc == 0, m.classes != 100)
    (tmp_path / "grey.pgm").write_text("P2 1 1 255 128\n")
    (tmp_path / "grey.yaml").write_text(text_no_mode.replace("m.pgm", "grey.pgm") + "mode: scale\n")
    expected = int(99 * (127 / 255 - 0.196) / (0.65 - 0.196))
    assert read_ros_map(tmp_path / "grey.yaml").classes.tolist() == [[expected]]


def test_ros_map_reader_errors(tmp_path: Path) -> None:
    m = _small()
    pgm, yaml = write_ros_map(tmp_path / "m", m)
    good = yaml.read_text()
    data = pgm.read_bytes()

    def yaml_with(text: str) -> Path:
        p = tmp_path / "bad.yaml"
        p.write_text(text)
        return p

    with pytest.raises(LogFormatError, match=r"bad\.yaml: missing required field 'resolution'"):
        read_ros_map(yaml_with(good.replace("resolution: 0.1\n", "")))
    with pytest.raises(LogFormatError, match=r"bad\.yaml:3: origin: expected \[x, y, yaw\]"):
        read_ros_map(yaml_with(good.replace("origin: [-1.5, 2.0, 0.25]", "origin: [1, 2]")))
    with pytest.raises(LogFormatError, match=r"bad\.yaml:2: resolution: expected a number"):
        read_ros_map(yaml_with(good.replace("resolution: 0.1", "resolution: fine")))
    with pytest.raises(LogFormatError, match="negate: expected 0 or 1"):
        read_ros_map(yaml_with(good.replace("negate: 0", "negate: 2")))
    with pytest.raises(LogFormatError, match="mode: expected trinary, scale or raw"):
        read_ros_map(yaml_with(good.replace("mode: trinary", "mode: fancy")))
    with pytest.raises(LogFormatError, match="image: .* does not exist"):
        read_ros_map(yaml_with(good.replace("m.pgm", "nope.pgm")))
    # The image is read by Pillow: damaged or foreign files name the image.
    (tmp_path / "m.pgm").write_bytes(data[:-5])
    with pytest.raises(LogFormatError, match=r"m\.pgm: cannot read the map image: .*truncated"):
        read_ros_map(yaml)
    (tmp_path / "m.pgm").write_bytes(b"P5\n4 3\n")
    with pytest.raises(LogFormatError, match=r"m\.pgm: (cannot read the map image|not an image)"):
        read_ros_map(yaml)
    (tmp_path / "m.pgm").write_bytes(b"GIF-but-not-really")
    with pytest.raises(LogFormatError, match=r"m\.pgm: not an image Pillow reads"):
        read_ros_map(yaml)
    (tmp_path / "m.pgm").write_bytes(b"P2\n4 3\n255\n1 2 3\n")
    with pytest.raises(LogFormatError, match=r"m\.pgm: cannot read the map image"):
        read_ros_map(yaml)
    # YAML errors keep the file and line.
    with pytest.raises(LogFormatError, match=r"bad\.yaml:4: not valid YAML: while parsing a flow sequence \(from line 3\)"):
        read_ros_map(yaml_with("image: m.pgm\nresolution: 0.1\norigin: [1, 2, 3\n"))
    with pytest.raises(LogFormatError, match=r"bad\.yaml:4: field 'image' given twice"):
        read_ros_map(yaml_with(good.replace("negate: 0", "image: m.pgm")))
    with pytest.raises(LogFormatError, match=r"bad\.yaml:1: expected 'key: value' fields, got a sequence"):
        read_ros_map(yaml_with("- image\n- m.pgm\n"))
    with pytest.raises(LogFormatError, match=r"bad\.yaml: empty map file"):
        read_ros_map(yaml_with("# nothing\n"))
    with pytest.raises(LogFormatError, match=r"bad\.yaml:1: image: expected a file name, got \['m.pgm'\]"):
        read_ros_map(yaml_with(good.replace("image: m.pgm", "image: [m.pgm]")))
    with pytest.raises(LogFormatError, match=r"bad\.yaml:4: negate: expected a number, got True"):
        read_ros_map(yaml_with(good.replace("negate: 0", "negate: true")))
    with pytest.raises(DynslamError, match="classes must be ROS occupancy"):
        write_ros_map(tmp_path / "x", MapArrays(np.full((2, 2), 120, dtype=np.int16), 0.1, (0, 0)))
    with pytest.raises(DynslamError, match="resolution"):
        write_ros_map(tmp_path / "x", MapArrays(m.classes, -1.0, (0, 0)))



def _pillow_png(path: Path, pixels: np.ndarray, mode: str) -> None:
    from PIL import Image

    Image.fromarray(pixels, mode=mode).save(path)


def test_ros_map_reader_takes_map_server_files_written_by_hand(tmp_path: Path) -> None:
    """What map_server takes: PNG images, flow mappings, lists over several lines, comments."""
    m = _small()
    pgm, _ = write_ros_map(tmp_path / "m", m)
    _, _, pix = _pgm_pixels(pgm)
    _pillow_png(tmp_path / "t.png", pix, "L")
    # A flow mapping over two lines, a plain `image: t.png`, a comment.
    (tmp_path / "flow.yaml").write_text(
        "# saved by hand\n{image: t.png, resolution: 0.1, origin: [-1.5, 2.0, 0.25],\n"
        " negate: 0, occupied_thresh: 0.65, free_thresh: 0.196}\n"
    )
    back = read_ros_map(tmp_path / "flow.yaml")
    np.testing.assert_array_equal(back.classes, m.classes)
    assert back.resolution == 0.1 and back.origin == (-1.5, 2.0, 0.25)
    # A flow list spread over lines, a document start, numbers PyYAML reads as text (1e-1).
    (tmp_path / "multi.yaml").write_text(
        "---\nimage: \"t.png\"  # the picture\nresolution: 1e-1\norigin: [-1.5,\n"
        "         2.0,\n         0.25]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
        "mode: trinary\n"
    )
    back = read_ros_map(tmp_path / "multi.yaml")
    np.testing.assert_array_equal(back.classes, m.classes)
    assert back.resolution == 0.1 and back.origin == (-1.5, 2.0, 0.25)
    # An RGB PNG: the grey is the mean of the channels, as map_server takes it.
    rgb = np.repeat(pix[:, :, None], 3, axis=2)
    _pillow_png(tmp_path / "rgb.png", rgb, "RGB")
    text = (tmp_path / "multi.yaml").read_text()
    (tmp_path / "rgb.yaml").write_text(text.replace('"t.png"', "rgb.png"))
    np.testing.assert_array_equal(read_ros_map(tmp_path / "rgb.yaml").classes, m.classes)
    # RGBA in scale mode: a transparent pixel is unknown.
    alpha = np.full(pix.shape, 255, dtype=np.uint8)
    alpha[0, 0] = 0  # image top-left: map cell (row 2, col 0), free in the map
    rgba = np.dstack([rgb, alpha])
    _pillow_png(tmp_path / "rgba.png", rgba, "RGBA")
    (tmp_path / "rgba.yaml").write_text(
        text.replace('"t.png"', "rgba.png").replace("mode: trinary", "mode: scale")
    )
    sc = read_ros_map(tmp_path / "rgba.yaml").classes
    assert sc[2, 0] == -1
    np.testing.assert_array_equal(np.delete(sc.ravel(), 8) == 100, np.delete(m.classes.ravel(), 8) == 100)
    # A 16-bit PGM (maxval 65535) reads as its 8-bit picture.
    wide = (pix.astype(np.uint16) * 257).astype(">u2")
    (tmp_path / "wide.pgm").write_bytes(b"P5\n4 3\n65535\n" + wide.tobytes())
    (tmp_path / "wide.yaml").write_text(text.replace('"t.png"', "wide.pgm"))
    np.testing.assert_array_equal(read_ros_map(tmp_path / "wide.yaml").classes, m.classes)


def test_written_maps_are_cropped_to_the_known_area(tmp_path: Path) -> None:
    from dynslam.io.mapfiles import crop_map, map_file_names, write_map_files

    classes = np.full((40, 50), -1, dtype=np.int8)
    classes[10:20, 22:30] = 0
    classes[12, 25] = 100
    yaw = 0.3
    m = MapArrays(classes, 0.1, (1.0, -2.0, yaw))
    files = write_map_files(tmp_path / "out" / "m", m, margin=0.2)
    assert [f.name for f in files] == ["m.pgm", "m.yaml", "m.png"]  # no XML unless asked
    assert files == map_file_names(tmp_path / "out" / "m")
    back = read_ros_map(tmp_path / "out" / "m.yaml")
    # 10 x 8 known cells plus 2 cells on every side.
    assert back.classes.shape == (14, 12)
    assert (back.classes != -1).sum() == (classes != -1).sum()
    assert back.classes[2 + 2, 2 + 3] == 100
    # Cell (0, 0) of the cut map is cell (8, 20) of the whole one: the origin moves by
    # (20, 8) cells along the map's axes, turned by its yaw.
    dx, dy = 20 * 0.1, 8 * 0.1
    expected = (1.0 + np.cos(yaw) * dx - np.sin(yaw) * dy, -2.0 + np.sin(yaw) * dx + np.cos(yaw) * dy)
    np.testing.assert_allclose(back.origin[:2], expected, atol=1e-9)
    assert back.origin[2] == yaw
    assert crop_map(m, margin=0.2).classes.shape == (14, 12)
    # The margin stops at the map's edge; a map with nothing known is kept whole.
    assert crop_map(m, margin=10.0).classes.shape == classes.shape
    assert crop_map(MapArrays(np.full((3, 3), -1, dtype=np.int8), 0.1, (0, 0))).classes.shape == (3, 3)
    # Uncropped on request.
    write_map_files(tmp_path / "whole", m, crop=False)
    assert read_ros_map(tmp_path / "whole.yaml").classes.shape == classes.shape


def test_map_formats_and_the_gzipped_ieee1873(static_grid: _core.OccupancyGrid, tmp_path: Path) -> None:
    import gzip

    from dynslam.io.mapfiles import parse_map_formats, write_map_files

    assert parse_map_formats("ros,png,ieee1873") == ("ros", "png", "ieee1873")
    with pytest.raises(DynslamError, match="map format 'tiff' is not one of ros, png, ieee1873"):
        parse_map_formats("ros,tiff")
    files = write_map_files(tmp_path / "m", static_grid, "ieee1873,ieee1873.gz,ros")
    assert [f.name for f in files] == ["m.xml", "m.xml.gz", "m.pgm", "m.yaml"]
    plain, packed = files[0].read_bytes(), files[1].read_bytes()
    assert packed[:2] == b"\x1f\x8b" and gzip.decompress(packed) == plain
    assert len(packed) * 5 < len(plain)
    ros = read_ros_map(tmp_path / "m.yaml")
    for xml in files[:2]:
        ieee = read_ieee1873(xml)
        # Cropped as the ROS map is, and at the same origin.
        assert ieee.values.shape == ros.classes.shape
        np.testing.assert_allclose(ieee.origin, ros.origin, atol=1e-9)
        np.testing.assert_array_equal(ieee.classes(), ros.classes)
    # The cut grid's probabilities are the grid's own, in the cut window.
    whole = static_grid.probabilities()
    assert whole.shape[0] >= ieee.values.shape[0] and whole.shape[1] >= ieee.values.shape[1]
    (tmp_path / "bad.xml.gz").write_bytes(packed[: len(packed) // 2])
    with pytest.raises(LogFormatError, match=r"bad\.xml\.gz: damaged gzip file"):
        read_ieee1873(tmp_path / "bad.xml.gz")

# --------------------------------------------------------------------------------------------
# IEEE 1873-2015 XML
# --------------------------------------------------------------------------------------------


def test_ieee1873_round_trip_from_a_grid(static_grid: _core.OccupancyGrid, tmp_path: Path) -> None:
    path = write_ieee1873(tmp_path / "hall.xml", static_grid, map_location="simulated hall")
    m = read_ieee1873(path)
    expected = np.rint(static_grid.probabilities() * 100).astype(int)
    expected[static_grid.log_odds() == 0] = -1
    np.testing.assert_array_equal(m.values, expected)
    assert m.values.shape == static_grid.shape
    assert m.resolution == 0.05 and m.origin == (*static_grid.origin, 0.0)
    assert m.mdr_version == "IEEE Std 1873-2015" and m.map_id == "GridMap"
    assert m.metadata["authors"] == ["dynslam"] and m.metadata["map_location"] == "simulated hall"
    assert {(s, e) for s, e, _ in m.palette} == {(0, 100), (-1, -1)}
    # Classes with the grid's thresholds agree with the grid away from the threshold edges.
    p = static_grid.probabilities()
    clear = (np.abs(p - 0.65) > 0.01) & (np.abs(p - 0.35) > 0.01)
    np.testing.assert_array_equal(m.classes()[clear], static_grid.classify()[clear])


def test_ieee1873_round_trip_from_arrays(tmp_path: Path) -> None:
    m = _small()
    path = write_ieee1873(tmp_path / "small.xml", m, authors=("A <a@b>", "B & C"))
    back = read_ieee1873(path)
    np.testing.assert_array_equal(back.values, m.classes)
    np.testing.assert_array_equal(back.classes(), m.classes)
    assert back.origin == m.origin and back.resolution == m.resolution
    assert back.metadata["authors"] == ["A <a@b>", "B & C"]
    text = path.read_text()
    assert text.count("<cell ") == 12
    assert '<cell x="2" y="1" value="100"/>' in text  # y counts up from the offset


def test_ieee1873_validation_errors(tmp_path: Path) -> None:
    path = write_ieee1873(tmp_path / "small.xml", _small())
    good = path.read_text()

    def check(text: str, pattern: str) -> None:
        bad = tmp_path / "bad.xml"
        bad.write_text(text)
        with pytest.raises(LogFormatError, match=pattern):
            read_ieee1873(bad)

    lines = good.splitlines(keepends=True)
    offset_line = next(line for line in lines if "<offset " in line)
    cell_line = next(line for line in lines if "<cell " in line)
    check(good.replace(offset_line, ""), r"bad\.xml: <grid_map>: missing element <offset>")
    check(
        good.replace(cell_line, "", 1),
        r"<cells>: 11 <cell> elements, but num_cells_x × num_cells_y = 4 × 3 = 12",
    )
    check(good.replace(cell_line, cell_line + cell_line, 1), "13 <cell> elements")
    check(
        good.replace('num_cells_x="4"', 'num_cells_x="four"'),
        r"<grid_map> num_cells_x='four': expected an integer",
    )
    check(good.replace(' resolution="0.1"', ""), r"<grid_map>: missing attribute 'resolution'")
    check(
        good.replace('offset_y="2.0"', 'offset_y="north"'),
        r"<offset> offset_y='north': expected a number",
    )
    check(
        good.replace('<cell x="3" y="2"', '<cell x="4" y="2"'),
        r"<cell> number 11 \(x=4, y=2\): outside",
    )
    check(good.replace('<cell x="3" y="2"', '<cell x="2" y="2"'), "cell x=3, y=2 is missing")
    cell = '<cell x="2" y="0" value="-1"'
    check(good.replace(cell, '<cell x="2" y="0" value="150"'), "value 150 lies in no <palette>")
    check(good.replace(cell, '<cell x="2" y="0" value="1.5"'), "must be integers")
    check(good.replace(cell, '<cell x="2" y="0"'), "missing attribute 'value'")
    no_meta = good.replace("<metadata>", "<meta>").replace("</metadata>", "</meta>")
    check(no_meta, "missing element <metadata>")
    check(good.replace("grid_map", "topo_map"), "root element is <topo_map>")
    check(good[:-30], r"bad\.xml:\d+: not well-formed XML")


# --------------------------------------------------------------------------------------------
# PNG
# --------------------------------------------------------------------------------------------


def decode_png(data: bytes) -> np.ndarray:
    """A tiny decoder for what write_png produces: 8-bit grayscale, not interlaced."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert crc == zlib.crc32(kind + body), kind
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
        pos += 12 + length
    assert header is not None
    width, height, depth, colour, compression, filtering, interlace = header
    assert (depth, colour, compression, filtering, interlace) == (8, 0, 0, 0, 0)
    raw = zlib.decompress(idat)
    assert len(raw) == height * (width + 1)
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, width + 1)
    assert (rows[:, 0] == 0).all()  # filter type None on every row
    return rows[:, 1:]


def test_png_decodes_to_the_pgm_picture(static_grid: _core.OccupancyGrid, tmp_path: Path) -> None:
    png = decode_png(write_png(tmp_path / "hall.png", static_grid).read_bytes())
    pgm, _ = write_ros_map(tmp_path / "hall", static_grid)
    _, _, pix = _pgm_pixels(pgm)
    np.testing.assert_array_equal(png, pix)
    # North up: the top picture row is the map's highest row.
    classes = static_grid.classify()
    np.testing.assert_array_equal(png[0] == OCCUPIED_PIXEL, classes[-1] == 100)
    big = decode_png(write_png(tmp_path / "big.png", _small(), scale=3).read_bytes())
    assert big.shape == (9, 12)
    assert big[0, 0] == UNKNOWN_PIXEL
    assert big[8, 0] == OCCUPIED_PIXEL and big[0, 3] == OCCUPIED_PIXEL
    with pytest.raises(DynslamError, match="scale"):
        write_png(tmp_path / "x.png", _small(), scale=0)
    with pytest.raises(DynslamError, match="empty"):
        write_png(tmp_path / "x.png", _core.OccupancyGrid())
