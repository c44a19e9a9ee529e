"""Detection on real recordings: the yardstick for every perception or SLAM change.

Runs ``dynslam detect`` (as a user would, in a subprocess) on the real logs in
``../shared/data/`` and prints one table:

- ``obj/100``: objects reported per 100 scans;
- ``static/100``: of those, objects on something that stays put, per 100 scans. Label-free
  (:mod:`dynslam.perception.persistence`): the object's 0.3 m surroundings hold returns in at least half of
  the scans within 5 s before and after it. Nobody walks through the same 0.3 m for 5 s, so these
  are false objects whatever labels say; a log with nobody in it should score 0;
- ``recall``/``prec*``: on ``people-moving-robot.bag.zip``, against the 153 clicked person
  positions (``/ground_truth_people_tracks``, in the laser frame, matched to scans by bag time).
  Recall counts the clicks of moving people: those whose other clicks within 2 s show them going
  at 0.3 m/s or more (a lone click: not static by the rule above); the bag also has people who
  stand and chat, which a detector of moving objects must not report. A person counts as found
  when an object of the same scan lies within 0.5 m. ``prec*`` is the share of objects in clicked scans
  within 0.5 m of a clicked person: the labels are sparse (many people in a scan were never
  clicked), so it understates precision;
- ``F1``: on ``people-stationary-robot.bag`` (``--poses fixed``) against the truth that
  ``dynslam label`` derives from a per-beam background model, scored by ``dynslam eval``.

A second table maps ``people-moving-robot.bag.zip`` with ``dynslam slam --map``: the share of
valid beams excluded as dynamic, the occupied cells, and the share of the structure cells (hit
by returns in at least 10 scans at SLAM's poses, cells within 0.5 m of a clicked person aside)
that the map marks occupied within one cell, with removal and without.

    python benches/detection_real.py [--literal] [--only NAME] [--config detector.toml] [--json]

Figures and their commit go in ``benches/README.md``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dynslam.eval.detections import evaluate, load_detections
from dynslam.eval.slam import read_poses
from dynslam.geometry import compose
from dynslam.io.datasets import open_dataset, read_person_labels
from dynslam.io.mapfiles import read_ros_map
from dynslam.perception.occupancy import build_map
from dynslam.perception.persistence import PosedPoints, persistent_places, structure_cells, structure_coverage

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
MOVING = "people-moving-robot.bag.zip"
STATIONARY = "people-stationary-robot.bag"
#: Radius (m) within which an object finds a clicked person.
LABEL_RADIUS = 0.5
#: Seconds within which a label's bag time matches a scan's bag time (the labels of the moving
#: bag sit about half a scan period, 67 ms, from the scan they were clicked on).
LABEL_TIME = 0.1

# (log, --poses, extra flags): the logs of the issue, each with its own poses and with SLAM's.
RUNS = [
    (MOVING, "log", []),
    (MOVING, "slam", []),
    ("fr079-corrected.log.gz", "log", []),
    ("fr079-corrected.log.gz", "slam", ["--no-log-poses"]),
    ("csail-robotlaser1.log", "log", []),
    ("csail-robotlaser1.log", "slam", ["--no-log-poses"]),
    (STATIONARY, "fixed", []),
]


@dataclass
class Row:
    """One line of the detection table."""

    log: str
    poses: str
    scans: int
    objects: int
    static: int
    recall: float | None = None
    precision_lower: float | None = None
    f1: float | None = None
    ms_per_cycle: float = 0.0
    seconds: float = 0.0

    def cells(self) -> list[str]:
        per100 = lambda n: f"{100.0 * n / max(self.scans, 1):.1f}"  # noqa: E731
        opt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
        return [
            self.log, self.poses, str(self.scans), per100(self.objects), per100(self.static),
            opt(self.recall), opt(self.precision_lower), opt(self.f1),
            f"{self.ms_per_cycle:.2f}", f"{self.seconds:.0f}",
        ]


HEADER = ["log", "poses", "scans", "obj/100", "static/100", "recall", "prec*", "F1", "ms/scan", "s"]


def _dynslam(*args: str, quiet: bool = True) -> dict:
    """Runs the CLI; returns its last line as JSON."""
    out = subprocess.run(
        [sys.executable, "-m", "dynslam.cli", *args, *(["--quiet"] if quiet else [])],
        check=True, capture_output=True, text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _posed(log: Path, poses_file: Path) -> tuple[list, np.ndarray, PosedPoints]:
    """The log's scans at the poses detection used (matched by stamp): scans, poses, points."""
    stamps, poses = read_poses(poses_file)
    table = {float(s): p for s, p in zip(stamps, poses)}
    scans, used = [], []
    for scan in open_dataset(log):
        pose = table.get(float(scan.stamp))
        if pose is not None:
            scans.append(scan)
            used.append(pose)
    return scans, np.array(used).reshape(-1, 3), PosedPoints.from_scans(scans, used)


def _scan_bag_times(log: Path) -> np.ndarray:
    """Bag time (s) of each LaserScan message, in log order: labels are matched by it, since
    the header stamps of this bag run 60-70 ms behind the bag times."""
    from rosbags.highlevel import AnyReader

    from dynslam.io.datasets import unpacked_bag

    with AnyReader([unpacked_bag(log)]) as bag:
        connections = [c for c in bag.connections if c.topic == "/scan"]
        return np.array([t * 1e-9 for _c, t, _raw in bag.messages(connections=connections)])


def _label_scores(
    log: Path, scans: list, poses: np.ndarray, posed: PosedPoints, detections: list
) -> tuple[float, float, int]:
    """Recall on the clicked moving people, the lower bound of precision, and the number of
    clicked positions left out of recall as standing people."""
    labels = read_person_labels(log)
    stamps = _scan_bag_times(log)[[scan.index for scan in scans]]
    by_scan: dict[int, list[np.ndarray]] = {}
    placed = []  # (scan k, person, global position, stamp)
    for label in labels:
        k = int(np.argmin(np.abs(stamps - label.stamp)))
        if abs(stamps[k] - label.stamp) > LABEL_TIME:
            continue
        g = compose(poses[k], [label.x, label.y, 0.0])[:2]
        by_scan.setdefault(k, []).append(g)
        placed.append((k, label.person, g, float(posed.stamps[k])))
    moving = _moving_labels(placed, posed)
    index_of = {scan.index: k for k, scan in enumerate(scans)}
    objects_by_scan: dict[int, list[np.ndarray]] = {}
    for d in detections:
        k = index_of.get(d.scan)
        if k is not None:
            objects_by_scan.setdefault(k, []).append(np.asarray(d.center))
    found = 0
    for (k, _person, g, _t), is_moving in zip(placed, moving):
        if is_moving:
            found += any(np.hypot(*(o - g)) <= LABEL_RADIUS for o in objects_by_scan.get(k, []))
    near = in_clicked = 0
    for k, people in by_scan.items():
        for o in objects_by_scan.get(k, []):
            in_clicked += 1
            near += any(np.hypot(*(o - g)) <= LABEL_RADIUS for g in people)
    print(f"{int(moving.sum())} of {len(placed)} clicks are of moving people", file=sys.stderr)
    return found / max(int(moving.sum()), 1), near / max(in_clicked, 1), int((~moving).sum())


#: Speed (m/s) from which a clicked person counts as moving.
MOVING_SPEED = 0.3


def _moving_labels(placed: list, posed: PosedPoints) -> np.ndarray:
    """Whether each clicked person moves: from the click of the same person farthest in time
    within 2 s, at least 0.5 s away (speed >= MOVING_SPEED, in the global frame; the longest
    span, so that click jitter counts little); a lone click by the persistence rule."""
    out = np.zeros(len(placed), dtype=bool)
    for i, (_k, person, g, t) in enumerate(placed):
        others = [(abs(t2 - t), g2, t2) for _k2, p2, g2, t2 in placed if p2 == person and 0.5 <= abs(t2 - t) <= 2.0]
        if others:
            _dt, g2, t2 = max(others, key=lambda o: o[0])
            out[i] = np.hypot(*(g2 - g)) / abs(t2 - t) >= MOVING_SPEED
        else:
            out[i] = not persistent_places(posed, g.reshape(1, 2), np.array([t]))[0]
    return out


def run_detection(name: str, poses: str, extra: list[str], tmp: Path, common: list[str]) -> Row:
    log = DATA / name
    det = tmp / f"{name}.{poses}.jsonl"
    used = tmp / f"{name}.{poses}.poses"
    t0 = time.perf_counter()
    summary = _dynslam("detect", str(log), "--poses", poses, *extra, *common, "--out", str(det), "--poses-out", str(used))
    seconds = time.perf_counter() - t0
    detections = load_detections(det)
    scans, pose_rows, posed = _posed(log, used)
    static = persistent_places(
        posed, np.array([d.center for d in detections]).reshape(-1, 2), np.array([d.stamp for d in detections])
    )
    row = Row(name, poses, summary["scans"], len(detections), int(static.sum()),
              ms_per_cycle=summary["ms_per_cycle"], seconds=seconds)
    if name == MOVING:
        row.recall, row.precision_lower, _ = _label_scores(log, scans, pose_rows, posed, detections)
    if name == STATIONARY:
        truth = tmp / "stationary.truth.json"
        if not truth.exists():
            _dynslam("label", str(log), "--out", str(truth), "--json", quiet=False)
        row.f1 = evaluate(det, truth).f1
    return row


@dataclass
class MapRow:
    """The map of the moving-robot bag, with and without removal of dynamic returns."""

    valid_beams: int
    excluded_beams: int
    occupied_cells: int
    structure_cells: int
    coverage: float
    occupied_cells_plain: int
    coverage_plain: float


def run_map(tmp: Path) -> MapRow:
    log = DATA / MOVING
    prefix = tmp / "moving-map"
    poses_file = tmp / "moving-map.poses"
    summary = _dynslam("slam", str(log), "--out", str(poses_file), "--map", str(prefix))
    scans, pose_rows, posed = _posed(log, poses_file)
    arrays = read_ros_map(prefix.with_suffix(".yaml"))
    resolution, origin = arrays.resolution, arrays.origin
    cells = structure_cells(posed, resolution, min_scans=10)
    # People's tracks aside: cells near a clicked person are not structure.
    stamps = _scan_bag_times(log)[[scan.index for scan in scans]]
    reach = int(np.ceil(LABEL_RADIUS / resolution))
    for label in read_person_labels(log):
        k = int(np.argmin(np.abs(stamps - label.stamp)))
        if abs(stamps[k] - label.stamp) > LABEL_TIME:
            continue
        gx, gy = compose(pose_rows[k], [label.x, label.y, 0.0])[:2]
        cx, cy = int(np.floor(gx / resolution)), int(np.floor(gy / resolution))
        for dx in range(-reach, reach + 1):
            for dy in range(-reach, reach + 1):
                if (dx * dx + dy * dy) * resolution**2 <= LABEL_RADIUS**2:
                    cells.discard((cx + dx, cy + dy))
    occupied = arrays.classes == 100
    plain, _ = build_map(scans, pose_rows, resolution=resolution, remove_dynamic=False)
    plain_occupied = plain.classify() == 100
    valid = sum(int(np.count_nonzero(s.valid)) for s in scans)
    return MapRow(
        valid_beams=valid,
        excluded_beams=int(summary["map"]["excluded_beams"]),
        occupied_cells=int(occupied.sum()),
        structure_cells=len(cells),
        coverage=structure_coverage(cells, occupied, origin[:2], resolution),
        occupied_cells_plain=int(plain_occupied.sum()),
        coverage_plain=structure_coverage(cells, plain_occupied, plain.origin, resolution),
    )


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"  # noqa: E731
    return "\n".join([line(header), "|" + "|".join("-" * (w + 2) for w in widths) + "|", *map(line, rows)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--literal", action="store_true", help="the paper's method")
    parser.add_argument("--config", type=Path, help="detector parameters (TOML)")
    parser.add_argument("--only", help="run only the logs whose name contains this")
    parser.add_argument("--no-map", action="store_true", help="leave out the map table")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON too")
    args = parser.parse_args(argv)
    if not DATA.is_dir():
        print(f"no real logs at {DATA}", file=sys.stderr)
        return 2
    common = (["--literal"] if args.literal else []) + (["--config", str(args.config)] if args.config else [])
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, poses, extra in RUNS:
            if args.only and args.only not in name:
                continue
            rows.append(run_detection(name, poses, extra, Path(tmp), common))
            print(" | ".join(rows[-1].cells()), file=sys.stderr, flush=True)
        print(_table(HEADER, [r.cells() for r in rows]))
        map_row = None
        if not args.no_map and not args.literal and (not args.only or args.only in MOVING):
            map_row = run_map(Path(tmp))
            m = map_row
            print()
            print(_table(
                ["map of " + MOVING, "excluded beams", "occupied cells", "structure cells", "structure kept"],
                [
                    ["with removal", f"{m.excluded_beams} of {m.valid_beams} ({100 * m.excluded_beams / m.valid_beams:.1f} %)",
                     str(m.occupied_cells), str(m.structure_cells), f"{100 * m.coverage:.1f} %"],
                    ["without removal", "0", str(m.occupied_cells_plain), str(m.structure_cells), f"{100 * m.coverage_plain:.1f} %"],
                ],
            ))
        if args.json:
            print(json.dumps({"rows": [asdict(r) for r in rows], "map": None if map_row is None else asdict(map_row)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
