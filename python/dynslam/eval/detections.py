"""Scoring dynamic-object detections against the simulator's ground truth.

The rule follows DR-SPAAM and the FROG benchmark, applied scan by scan:

* A mover is *counted* in a scan when it moves faster than ``min_speed`` (0.2 m/s), at least
  ``min_hits`` (5) beams hit it in that scan, and it has a hit centroid. Only counted movers can be
  missed.
* Detections and counted movers are matched one-to-one, nearest first: every (detection, counted
  mover) pair of the scan whose centre-to-hit-centroid distance is at most ``match_radius``
  (0.5 m) is sorted by distance and taken greedily, each detection and each mover at most once.
  A match is a true positive; a counted mover left unmatched is a false negative.
* Scans before ``first_judged_scan`` (scans 0 and 1) are not judged for recall, because a
  detector needs three scans to see motion. There a counted mover is neither a true positive nor
  a false negative, and a detection matched to one is *ignored* rather than a true positive (so a
  mover cannot add a true positive where it could never add a false negative). Detections there
  are still judged otherwise: any other detection can be a false positive.
* An unmatched detection within ``match_radius`` of the hit centroid or the pose of a mover that
  moves but is not counted (too few hits) is ignored: a detector is not faulted for seeing a
  barely visible mover; this holds in every scan, and wins over the next rule when both apply.
  Every other unmatched detection is a false positive: one on nothing, on a standing mover, or a
  second detection on an already matched mover (a split object). Counted movers are judged by
  their hit centroid only, since that is where the detector can see them.

Precision is ``tp / (tp + fp)`` and recall ``tp / (tp + fn)``. An empty denominator means there was
nothing to get wrong, so precision with no judged detection is 1.0 and recall with no counted
mover is 1.0; F1 is 0.0 when precision and recall are both 0. No figure is ever NaN.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from os import PathLike
from typing import Any

from dynslam.errors import DynslamError, LogFormatError
from dynslam.geometry import FloatArray, between, compose, pose_tuple, rotate, to_body, to_world

__all__ = [
    "Detection",
    "MoverInfo",
    "MoverState",
    "ScanScore",
    "Score",
    "Truth",
    "TruthScan",
    "evaluate",
    "load_detections",
    "load_truth",
    "score",
    "write_detections",
]

#: The value of ``format`` in a truth file this module reads.
TRUTH_FORMAT = "dynslam-truth/1"

_DETECTION_KEYS = ("scan", "stamp", "center", "bbox", "points", "track", "velocity")
_MOVER_KINDS = ("person", "cart")
# Beam labels below zero: -3 spurious return (glass), -2 no return, -1 static structure.
_LOWEST_LABEL = -3


@dataclass(frozen=True)
class Detection:
    """One detected dynamic object in one scan, as a line of a detections file."""

    #: 0-based index of the laser scan in the log.
    scan: int
    #: Time of the scan in seconds.
    stamp: float
    #: Centre [x, y] of the object in the log's global frame (metres).
    center: tuple[float, float]
    #: Bounding box [xmin, ymin, xmax, ymax] in the global frame (metres).
    bbox: tuple[float, float, float, float]
    #: Number of scan points on the object.
    points: int
    #: Track id, or None for an untracked detection.
    track: int | None = None
    #: Estimated velocity [vx, vy] in m/s, or None when unknown.
    velocity: tuple[float, float] | None = None
    #: 1-based line in the file it was read from, for messages; None when built in code.
    line: int | None = field(default=None, compare=False)
    #: The file it was read from, for messages; None when built in code.
    source: str | None = field(default=None, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The JSON Lines record of this detection (without ``line`` and ``source``)."""
        return {
            "scan": self.scan,
            "stamp": self.stamp,
            "center": list(self.center),
            "bbox": list(self.bbox),
            "points": self.points,
            "track": self.track,
            "velocity": None if self.velocity is None else list(self.velocity),
        }


@dataclass(frozen=True)
class MoverInfo:
    """A mover of the scenario, from the truth file's ``movers`` table."""

    id: int
    #: ``"person"`` or ``"cart"``.
    kind: str
    name: str


@dataclass(frozen=True)
class MoverState:
    """Where a mover is in one scan and how well the laser sees it."""

    id: int
    #: Pose [x, y, theta] in the global frame.
    pose: tuple[float, float, float]
    #: Velocity [vx, vy] in m/s.
    velocity: tuple[float, float]
    #: Speed in m/s, the figure the rule compares with ``min_speed``.
    speed: float
    #: Number of beams of this scan that hit the mover.
    hits: int
    #: Mean [x, y] of the points the beams hit on it, or None when there are none.
    hit_centroid: tuple[float, float] | None


@dataclass(frozen=True)
class TruthScan:
    """The truth of one laser scan."""

    scan: int
    stamp: float
    #: Laser pose [x, y, theta] in the global frame.
    pose: tuple[float, float, float]
    #: Per beam: -2 no return, -1 static structure, -3 spurious (glass), k >= 0 mover id.
    labels: tuple[int, ...]
    movers: tuple[MoverState, ...]


@dataclass(frozen=True)
class Truth:
    """A parsed truth file (``dynslam-truth/1``)."""

    scenario: str
    seed: int
    #: The simulated lidar's parameters, kept as the file gives them.
    lidar: dict[str, Any]
    movers: tuple[MoverInfo, ...]
    #: One entry per laser scan; ``scans[i].scan == i``.
    scans: tuple[TruthScan, ...]
    #: The file it was read from, for messages.
    path: str = ""
    #: ``"global"``: mover poses, velocities and hit centroids in the global frame;
    #: ``"sensor"``: in each scan's laser frame (hand labels clicked on the scan), see
    #: :func:`in_frame_of`.
    frame: str = "global"


@dataclass(frozen=True)
class ScanScore:
    """The counts of one scan."""

    scan: int
    tp: int
    fp: int
    fn: int
    ignored: int
    #: The true positives as (index of the detection within its scan, mover id) pairs.
    matches: tuple[tuple[int, int], ...] = ()


@dataclass(frozen=True)
class Score:
    """The result of scoring a detections file against a truth file."""

    tp: int
    fp: int
    fn: int
    #: Detections neither true nor false positives (see the module docstring).
    ignored: int
    #: Number of scans in the truth; detections of all of them are judged for precision.
    scans: int
    #: Number of scans judged for recall (those from ``first_judged_scan`` on).
    scans_judged: int
    precision: float
    recall: float
    f1: float
    #: False positives per 100 scans of the truth.
    fp_per_100_scans: float
    #: One record per truth scan, in scan order.
    per_scan: list[ScanScore]

    def to_dict(self) -> dict[str, Any]:
        """The score as plain JSON-serialisable data."""
        return asdict(self)

    def format_table(self) -> str:
        """A short human-readable summary: precision, recall, F1 and the counts behind them."""
        return "\n".join(
            [
                f"precision  {self.precision:.3f}  (tp {self.tp}, fp {self.fp})",
                f"recall     {self.recall:.3f}  (tp {self.tp}, fn {self.fn})",
                f"F1         {self.f1:.3f}",
                f"ignored    {self.ignored} detections",
                f"scans      {self.scans} ({self.scans_judged} judged for recall), "
                f"{self.fp_per_100_scans:.2f} FP per 100 scans",
            ]
        )


class _FieldError(Exception):
    """A bad field, raised while parsing and turned into a LogFormatError by the caller."""

    def __init__(self, field_path: str | None, problem: str) -> None:
        super().__init__(problem if field_path is None else f"field {field_path}: {problem}")


def _json_type(value: object) -> str:
    # Messages name JSON types, not Python ones: the reader of the message wrote JSON.
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        return "array"
    if isinstance(value, Mapping):
        return "object"
    return type(value).__name__


def _get(obj: Mapping[str, Any], key: str, parent: str | None = None) -> tuple[Any, str]:
    """The value of ``obj[key]`` and its field path, for the type checks that follow."""
    path = key if parent is None else f"{parent}.{key}"
    if key not in obj:
        raise _FieldError(path, "missing")
    return obj[key], path


def _object(value: object, path: str | None) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise _FieldError(path, f"expected an object, got {_json_type(value)}")
    return value


def _array(value: object, path: str) -> list[Any] | tuple[Any, ...]:
    if not isinstance(value, (list, tuple)):
        raise _FieldError(path, f"expected an array, got {_json_type(value)}")
    return value


def _int(value: object, path: str, minimum: int | None = None) -> int:
    # bool is an int in Python but `true` is not a count in JSON.
    if isinstance(value, bool) or not isinstance(value, int):
        raise _FieldError(path, f"expected an integer, got {_json_type(value)}")
    if minimum is not None and value < minimum:
        raise _FieldError(path, f"must be >= {minimum}, got {value}")
    return value


def _number(value: object, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _FieldError(path, f"expected a number, got {_json_type(value)}")
    number = float(value)
    # Python's json reads NaN and Infinity, which no scoring distance can use.
    if not math.isfinite(number):
        raise _FieldError(path, f"not a finite number ({value})")
    return number


def _vector(value: object, path: str, size: int) -> tuple[float, ...]:
    items = _array(value, path)
    if len(items) != size:
        raise _FieldError(path, f"expected {size} numbers, got {len(items)}")
    return tuple(_number(item, f"{path}[{i}]") for i, item in enumerate(items))


def _optional_vector(value: object, path: str, size: int) -> tuple[float, ...] | None:
    return None if value is None else _vector(value, path, size)


def _string(value: object, path: str) -> str:
    if not isinstance(value, str):
        raise _FieldError(path, f"expected a string, got {_json_type(value)}")
    return value


def _parse_detection(obj: object, line: int | None, source: str | None) -> Detection:
    """One detection record, checked field by field; raises _FieldError."""
    obj = _object(obj, None)
    scan = _int(*_get(obj, "scan"), minimum=0)
    stamp = _number(*_get(obj, "stamp"))
    center = _vector(*_get(obj, "center"), 2)
    bbox = _vector(*_get(obj, "bbox"), 4)
    if bbox[0] > bbox[2]:
        raise _FieldError("bbox", f"xmin {bbox[0]} > xmax {bbox[2]}")
    if bbox[1] > bbox[3]:
        raise _FieldError("bbox", f"ymin {bbox[1]} > ymax {bbox[3]}")
    points = _int(*_get(obj, "points"), minimum=0)
    track, track_path = _get(obj, "track")
    velocity = _optional_vector(*_get(obj, "velocity"), 2)
    return Detection(
        scan=scan,
        stamp=stamp,
        center=center,  # type: ignore[arg-type]
        bbox=bbox,  # type: ignore[arg-type]
        points=points,
        track=None if track is None else _int(track, track_path),
        velocity=velocity,  # type: ignore[arg-type]
        line=line,
        source=source,
    )


def load_detections(path: str | PathLike[str]) -> list[Detection]:
    """Read a detections file (JSON Lines, one object a line; blank lines allowed).

    Every line is checked; a bad one raises :class:`LogFormatError` naming the file, the 1-based
    line and the field. Keys beyond the schema are ignored, so detectors may add their own (a
    confidence, say). An empty file holds zero detections.
    """
    source = str(path)
    detections = []
    # Binary, so that a line that is not UTF-8 is reported with its number.
    with open(path, "rb") as stream:
        for number, raw in enumerate(stream, start=1):
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as error:
                raise LogFormatError(source, number, f"not UTF-8 text ({error.reason})") from None
            if not text.strip():
                continue
            try:
                obj = json.loads(text)
            except json.JSONDecodeError as error:
                raise LogFormatError(
                    source, number, f"not JSON: {error.msg} (column {error.colno})"
                ) from None
            try:
                detections.append(_parse_detection(obj, number, source))
            except _FieldError as error:
                raise LogFormatError(source, number, str(error)) from None
    return detections


def write_detections(
    path: str | PathLike[str], records: Iterable[Detection | Mapping[str, Any]]
) -> None:
    """Write detections as a JSON Lines file :func:`load_detections` reads.

    ``records`` are :class:`Detection` objects or dicts with the schema's keys. All of them are
    checked before the file is opened, so a bad record leaves no half-written file; the error is a
    :class:`LogFormatError` naming the line the record would have had. Numbers are written as
    given, unrounded. Unlike the reader, the writer refuses keys beyond the schema, which are
    most likely typos.
    """
    target = str(path)
    lines = []
    for number, record in enumerate(records, start=1):
        obj = record.to_dict() if isinstance(record, Detection) else record
        try:
            if isinstance(obj, Mapping):
                unknown = sorted(set(obj) - set(_DETECTION_KEYS))
                if unknown:
                    raise _FieldError(unknown[0], "not a detection field")
            detection = _parse_detection(obj, number, target)
        except _FieldError as error:
            raise LogFormatError(target, number, str(error)) from None
        lines.append(json.dumps(detection.to_dict(), allow_nan=False) + "\n")
    with open(path, "w", encoding="utf-8") as stream:
        stream.writelines(lines)


def _parse_mover_state(obj: object, path: str, known: set[int]) -> MoverState:
    obj = _object(obj, path)
    mover_id = _int(*_get(obj, "id", path))
    if mover_id not in known:
        raise _FieldError(f"{path}.id", f"{mover_id} is not in the movers table")
    pose = _vector(*_get(obj, "pose", path), 3)
    velocity = _vector(*_get(obj, "velocity", path), 2)
    speed = _number(*_get(obj, "speed", path))
    if speed < 0:
        raise _FieldError(f"{path}.speed", f"must be >= 0, got {speed}")
    hits = _int(*_get(obj, "hits", path), minimum=0)
    hit_centroid = _optional_vector(*_get(obj, "hit_centroid", path), 2)
    return MoverState(
        id=mover_id,
        pose=pose,  # type: ignore[arg-type]
        velocity=velocity,  # type: ignore[arg-type]
        speed=speed,
        hits=hits,
        hit_centroid=hit_centroid,  # type: ignore[arg-type]
    )


def _parse_labels(value: object, path: str, known: set[int]) -> tuple[int, ...]:
    labels = _array(value, path)
    for index, label in enumerate(labels):
        _int(label, f"{path}[{index}]")
        if label < _LOWEST_LABEL or (label >= 0 and label not in known):
            raise _FieldError(f"{path}[{index}]", f"{label} is neither -3, -2, -1 nor a mover id")
    return tuple(labels)


def _parse_scan(obj: object, index: int, known: set[int]) -> TruthScan:
    path = f"scans[{index}]"
    obj = _object(obj, path)
    scan = _int(*_get(obj, "scan", path))
    # Detections name scans by index, so the truth must hold every scan in order.
    if scan != index:
        raise _FieldError(f"{path}.scan", f"expected {index} (scans in order from 0), got {scan}")
    states = []
    seen: set[int] = set()
    stamp = _number(*_get(obj, "stamp", path))
    pose = _vector(*_get(obj, "pose", path), 3)
    labels = _parse_labels(*_get(obj, "labels", path), known)
    for i, item in enumerate(_array(*_get(obj, "movers", path))):
        state = _parse_mover_state(item, f"{path}.movers[{i}]", known)
        if state.id in seen:
            raise _FieldError(f"{path}.movers[{i}].id", f"mover {state.id} appears twice")
        seen.add(state.id)
        states.append(state)
    return TruthScan(
        scan=scan,
        stamp=stamp,
        pose=pose,  # type: ignore[arg-type]
        labels=labels,
        movers=tuple(states),
    )


def _parse_truth(data: object, path: str) -> Truth:
    data = _object(data, None)
    # The format tag first: a file of another format would otherwise fail on some odd field.
    tag, _ = _get(data, "format")
    if tag != TRUTH_FORMAT:
        raise _FieldError("format", f"expected {TRUTH_FORMAT!r}, got {tag!r}")
    scenario = _string(*_get(data, "scenario"))
    seed = _int(*_get(data, "seed"))
    lidar = _object(*_get(data, "lidar"))
    movers: list[MoverInfo] = []
    for i, item in enumerate(_array(*_get(data, "movers"))):
        item = _object(item, f"movers[{i}]")
        mover_id = _int(*_get(item, "id", f"movers[{i}]"), minimum=0)
        if any(m.id == mover_id for m in movers):
            raise _FieldError(f"movers[{i}].id", f"mover {mover_id} appears twice")
        kind = _string(*_get(item, "kind", f"movers[{i}]"))
        if kind not in _MOVER_KINDS:
            raise _FieldError(f"movers[{i}].kind", f"expected 'person' or 'cart', got {kind!r}")
        name = _string(*_get(item, "name", f"movers[{i}]"))
        movers.append(MoverInfo(id=mover_id, kind=kind, name=name))
    known = {m.id for m in movers}
    scans = _array(*_get(data, "scans"))
    frame = "global"
    if "frame" in data:
        frame = _string(data["frame"], "frame")
        if frame not in ("global", "sensor"):
            raise _FieldError("frame", f"expected 'global' or 'sensor', got {frame!r}")
    return Truth(
        frame=frame,
        scenario=scenario,
        seed=seed,
        lidar=dict(lidar),
        movers=tuple(movers),
        scans=tuple(_parse_scan(item, i, known) for i, item in enumerate(scans)),
        path=path,
    )


def load_truth(path: str | PathLike[str]) -> Truth:
    """Read a truth file written by the simulator (format ``dynslam-truth/1``).

    A file that is not JSON, has another format tag, or lacks or mistypes a field raises
    :class:`LogFormatError` whose message names the field path, e.g.
    ``truth.json: field scans[3].movers[0].speed: missing``. Beyond types, it checks that scans
    are numbered 0, 1, 2, ... in order, that every mover id in a scan or a label is in the
    ``movers`` table, and that no mover appears twice in a scan.
    """
    source = str(path)
    try:
        with open(path, encoding="utf-8") as stream:
            data = json.load(stream)
    except UnicodeDecodeError as error:
        raise LogFormatError(source, None, f"not UTF-8 text ({error.reason})") from None
    except json.JSONDecodeError as error:
        raise LogFormatError(
            source, error.lineno, f"not JSON: {error.msg} (column {error.colno})"
        ) from None
    try:
        return _parse_truth(data, source)
    except _FieldError as error:
        raise LogFormatError(source, None, str(error)) from None


def _near(a: tuple[float, ...], b: tuple[float, ...] | None, radius: float) -> bool:
    return b is not None and math.hypot(a[0] - b[0], a[1] - b[1]) <= radius


def _ratio(numerator: int, denominator: int) -> float:
    # An empty denominator means nothing could go wrong (see the module docstring).
    return numerator / denominator if denominator else 1.0


def score(
    detections: Iterable[Detection],
    truth: Truth,
    *,
    match_radius: float = 0.5,
    min_speed: float = 0.2,
    min_hits: int = 5,
    first_judged_scan: int = 2,
) -> Score:
    """Score detections against the truth with the rule of the module docstring.

    A detection whose scan is not in the truth raises :class:`LogFormatError` naming its file and
    line (``<detections>`` and no line for detections built in code).
    """
    if not (math.isfinite(match_radius) and match_radius > 0):
        raise DynslamError(f"match_radius must be a positive number, got {match_radius}")
    if not (math.isfinite(min_speed) and min_speed >= 0):
        raise DynslamError(f"min_speed must be a number >= 0, got {min_speed}")
    if min_hits < 0 or first_judged_scan < 0:
        raise DynslamError(
            f"min_hits and first_judged_scan must be >= 0, got {min_hits}, {first_judged_scan}"
        )

    by_scan: dict[int, list[Detection]] = {}
    for detection in detections:
        if not 0 <= detection.scan < len(truth.scans):
            held = f"0..{len(truth.scans) - 1}" if truth.scans else "it has no scans"
            raise LogFormatError(
                detection.source or "<detections>",
                detection.line,
                f"scan {detection.scan} is not in truth ({held})",
            )
        by_scan.setdefault(detection.scan, []).append(detection)

    per_scan = []
    for truth_scan in truth.scans:
        scan_detections = by_scan.get(truth_scan.scan, [])
        judged = truth_scan.scan >= first_judged_scan
        moving = [m for m in truth_scan.movers if m.speed > min_speed]
        # Hit centroids of the counted movers, the points detections are matched to.
        counted = [m for m in moving if m.hits >= min_hits and m.hit_centroid is not None]
        centroids = [m.hit_centroid for m in counted if m.hit_centroid is not None]  # all: narrows the type
        # Moving but too poorly seen to be counted: detections on them are not held against
        # the detector.
        faint = [m for m in moving if m.hits < min_hits or m.hit_centroid is None]

        pairs = []
        for d_index, detection in enumerate(scan_detections):
            for m_index, centroid in enumerate(centroids):
                distance = math.hypot(
                    detection.center[0] - centroid[0], detection.center[1] - centroid[1]
                )
                if distance <= match_radius:
                    pairs.append((distance, d_index, m_index))
        # Nearest first over the whole scan; ties fall back to file order, then truth order.
        pairs.sort()
        matched_detections: set[int] = set()
        matched_movers: set[int] = set()
        chosen: set[tuple[int, int]] = set()
        for _, d_index, m_index in pairs:
            if d_index not in matched_detections and m_index not in matched_movers:
                matched_detections.add(d_index)
                matched_movers.add(m_index)
                chosen.add((d_index, m_index))

        matches = len(matched_detections)
        tp = matches if judged else 0
        fn = len(centroids) - matches if judged else 0
        # In unjudged scans a match is ignored so that it cannot inflate precision (module doc).
        ignored = 0 if judged else matches
        fp = 0
        for d_index, detection in enumerate(scan_detections):
            if d_index in matched_detections:
                continue
            if any(
                _near(detection.center, m.hit_centroid, match_radius)
                or _near(detection.center, m.pose, match_radius)
                for m in faint
            ):
                ignored += 1
            else:
                fp += 1
        pairs_kept = tuple((d, counted[m].id) for d, m in sorted(chosen)) if judged else ()
        per_scan.append(
            ScanScore(scan=truth_scan.scan, tp=tp, fp=fp, fn=fn, ignored=ignored, matches=pairs_kept)
        )

    tp = sum(s.tp for s in per_scan)
    fp = sum(s.fp for s in per_scan)
    fn = sum(s.fn for s in per_scan)
    precision = _ratio(tp, tp + fp)
    recall = _ratio(tp, tp + fn)
    return Score(
        tp=tp,
        fp=fp,
        fn=fn,
        ignored=sum(s.ignored for s in per_scan),
        scans=len(truth.scans),
        scans_judged=sum(1 for s in truth.scans if s.scan >= first_judged_scan),
        precision=precision,
        recall=recall,
        f1=2 * precision * recall / (precision + recall) if precision + recall else 0.0,
        fp_per_100_scans=100.0 * fp / len(truth.scans) if truth.scans else 0.0,
        per_scan=per_scan,
    )


def _as_xy(vector: FloatArray) -> tuple[float, float]:
    return (float(vector[0]), float(vector[1]))


def in_frame_of(truth: Truth, poses: Sequence[Sequence[float]] | None = None) -> Truth:
    """The truth with every mover state in the frame the detections were made in.

    A ``"sensor"``-frame truth is carried by each scan's laser pose: ``poses[i]`` for scan ``i``
    (the poses the detector used, e.g. from ``dynslam detect --poses-out``), else the truth's own
    scan poses. A ``"global"`` truth is returned as it is, unless ``poses`` is given (then it is an
    error: its movers are in its own global frame already).
    """
    if truth.frame == "global":
        if poses is not None:
            raise DynslamError(f"{truth.path or 'truth'}: its movers are in the global frame; poses are for 'sensor' labels")
        return truth
    if poses is not None and len(poses) != len(truth.scans):
        raise DynslamError(
            f"{truth.path or 'truth'}: {len(truth.scans)} scans but {len(poses)} poses to carry their labels"
        )
    scans = []
    for k, ts in enumerate(truth.scans):
        x, y, th = (float(v) for v in (ts.pose if poses is None else poses[k]))
        if not all(math.isfinite(v) for v in (x, y, th)):
            raise DynslamError(f"{truth.path or 'truth'}: pose of scan {k} is not finite")

        def carry(px: float, py: float) -> tuple[float, float]:
            return _as_xy(to_world((x, y, th), (px, py)))

        movers = tuple(
            MoverState(
                id=m.id,
                pose=pose_tuple(compose((x, y, th), m.pose)),
                # A velocity clicked in the laser frame is relative to the sensor's axes, not its
                # motion: only turned.
                velocity=_as_xy(rotate(th, m.velocity)),
                speed=m.speed,
                hits=m.hits,
                hit_centroid=None if m.hit_centroid is None else carry(*m.hit_centroid),
            )
            for m in ts.movers
        )
        scans.append(TruthScan(scan=ts.scan, stamp=ts.stamp, pose=(x, y, th), labels=ts.labels, movers=movers))
    return Truth(
        scenario=truth.scenario, seed=truth.seed, lidar=truth.lidar, movers=truth.movers,
        scans=tuple(scans), path=truth.path, frame="global",
    )


def in_sensor_frame(truth: Truth) -> Truth:
    """The truth with every mover state in its scan's laser frame (the inverse of
    :func:`in_frame_of` with the truth's own poses): labels as a person clicking on each scan
    would give them, to be carried into whatever frame a detector ran in."""
    if truth.frame == "sensor":
        return truth
    scans = []
    for ts in truth.scans:
        x, y, th = ts.pose

        def local(px: float, py: float) -> tuple[float, float]:
            return _as_xy(to_body((x, y, th), (px, py)))

        movers = tuple(
            MoverState(
                id=m.id,
                pose=pose_tuple(between((x, y, th), m.pose)),
                velocity=_as_xy(rotate(-th, m.velocity)),
                speed=m.speed,
                hits=m.hits,
                hit_centroid=None if m.hit_centroid is None else local(*m.hit_centroid),
            )
            for m in ts.movers
        )
        scans.append(TruthScan(scan=ts.scan, stamp=ts.stamp, pose=ts.pose, labels=ts.labels, movers=movers))
    return Truth(
        scenario=truth.scenario, seed=truth.seed, lidar=truth.lidar, movers=truth.movers,
        scans=tuple(scans), path=truth.path, frame="sensor",
    )


def evaluate(
    detections_path: str | PathLike[str],
    truth_path: str | PathLike[str],
    poses: Sequence[Sequence[float]] | None = None,
    **kwargs: Any,
) -> Score:
    """Load a detections file and a truth file and :func:`score` them; ``kwargs`` go to it.

    A truth with labels in each scan's sensor frame is first carried into the detections' frame
    by ``poses`` (one per truth scan), else by its own scan poses (:func:`in_frame_of`).
    """
    truth = in_frame_of(load_truth(truth_path), poses)
    return score(load_detections(detections_path), truth, **kwargs)


@dataclass(frozen=True)
class TrackingScore:
    """How well tracks follow the movers, from the true positives of a :class:`Score`."""

    #: Times the track id matched to a mover changed from one matched scan to the next.
    id_switches: int
    #: Movers matched at least once.
    movers_matched: int
    #: True positives that carry a velocity (a confirmed track).
    speed_samples: int
    #: Median of |estimated speed - true speed| / true speed over those samples.
    median_speed_error: float
    #: Share of those samples within 10 % of the true speed.
    within_10_percent: float
    #: Per track: relative error of its mean speed against the mean true speed, over the same
    #: scans, of the walker it follows (the mover it was matched to most often): the paper's
    #: "average speed". The worst of them.
    worst_mean_speed_error: float
    #: Tracks whose mean speed is within 10 % of their walker's, and tracks with a speed at all.
    tracks_within_10_percent: int
    tracks_with_speed: int
    #: Speed samples left out of the per-track figures because the track was then matched to a
    #: mover other than the one it follows: an id swap, which ``id_switches`` counts.
    swapped_samples: int

    def to_dict(self) -> dict[str, Any]:
        """The score as plain data."""
        return asdict(self)


def tracking_score(
    detections: Iterable[Detection],
    truth: Truth,
    result: Score,
    kinds: tuple[str, ...] | None = ("person",),
) -> TrackingScore:
    """Id switches and speed errors of the detections that ``result`` matched to movers.

    Speed errors count only movers of the given ``kinds`` (walkers by default; ``None`` for all).
    """
    kind_of = {m.id: m.kind for m in truth.movers}
    by_scan: dict[int, list[Detection]] = {}
    for detection in detections:
        by_scan.setdefault(detection.scan, []).append(detection)
    last_track: dict[int, int | None] = {}
    switches = 0
    errors: list[float] = []
    per_pair: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for scan_score in result.per_scan:
        movers = {m.id: m for m in truth.scans[scan_score.scan].movers}
        for d_index, mover_id in scan_score.matches:
            detection = by_scan[scan_score.scan][d_index]
            if mover_id in last_track and detection.track != last_track[mover_id]:
                switches += 1
            last_track[mover_id] = detection.track
            true_speed = movers[mover_id].speed
            wanted = kinds is None or kind_of.get(mover_id) in kinds
            if wanted and detection.velocity is not None and true_speed > 0:
                estimate = math.hypot(*detection.velocity)
                errors.append(abs(estimate - true_speed) / true_speed)
                if detection.track is not None:
                    per_pair.setdefault((mover_id, detection.track), []).append((estimate, true_speed))
    errors.sort()
    median = errors[len(errors) // 2] if errors else 0.0
    followed: dict[int, int] = {}
    for (mover_id, track), samples in per_pair.items():
        best = followed.get(track)
        if best is None or len(samples) > len(per_pair[(best, track)]):
            followed[track] = mover_id
    worst = 0.0
    within = 0
    swapped = 0
    for (mover_id, track), samples in per_pair.items():
        if followed[track] != mover_id:
            swapped += len(samples)
            continue
        est = sum(e for e, _ in samples) / len(samples)
        true = sum(t for _, t in samples) / len(samples)
        error = abs(est - true) / true
        worst = max(worst, error)
        within += error <= 0.1
    return TrackingScore(
        id_switches=switches,
        movers_matched=len(last_track),
        speed_samples=len(errors),
        median_speed_error=median,
        within_10_percent=sum(1 for e in errors if e <= 0.1) / len(errors) if errors else 1.0,
        worst_mean_speed_error=worst,
        tracks_within_10_percent=within,
        tracks_with_speed=len(followed),
        swapped_samples=swapped,
    )
