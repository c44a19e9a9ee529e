"""Ground-truth labels for a log from a *stationary* laser, from a per-beam background model.

A laser that does not move sees the same static surface along each beam in every scan; a return
clearly shorter than that surface comes from something in front of it. For a log without hand
labels (the ``people-stationary-robot.bag`` of the shared data, say) this gives a labelled real
test for detection: :func:`label_stationary` derives, and :func:`write_labels` writes, a truth
file of the simulator's format (``dynslam-truth/1``) that :func:`dynslam.eval.detections.load_truth`
reads and ``dynslam eval`` scores detections against.

Frame. The sensor is taken to stand still at the origin: every scan's pose is ``[0, 0, 0]`` and
the global frame of the truth file **is the laser frame** (x ahead, y to the left). A detector
scored against these labels must also place its detections with pose ``[0, 0, 0]`` (for a
CARMEN log that carries a constant laser pose, that means ignoring the pose).

Method, in four steps:

1. **Background per beam.** Over the whole log, each beam's valid returns are sorted and the
   densest window of ``2 * window`` metres (default 0.1 m either side) is found. When that
   window holds returns in at least ``min_support`` (0.25) of *all* scans, the beam has a static
   surface, and its background range is the median of the returns in that window. Otherwise
   the beam is *open* (mostly no return, or returns from passers-by scattered over many ranges)
   and its background is ``range_max``. The densest window rather than a plain percentile,
   because on the real bag some static beams are far, dark surfaces that return in only 40-60 %
   of the scans (a plain percentile over all scans, no-return counted as ``range_max``, calls
   them open and their returns foreground), and because it stays right when occluders at
   varying ranges cover a beam more than half of the time. On the bag the support of the
   densest window is bimodal: 157 beams >= 0.4 (static), 355 <= 0.15 (open; the 0.10-0.15 ones
   are people standing at the start and the end of the log); none in between, so 0.25 sits in
   the gap. The static beams are occluded (a return shorter than background - margin) in 8.5 %
   of the scans at the median, 10.5 % at the 95th percentile and 15.6 % at most, so for them
   the median of the valid returns, or their 80th-90th percentile, would give the same
   background (within 1 cm).
2. **Foreground beams.** A valid return shorter than its beam's background by more than
   ``margin`` (0.2 m; on the bag the robust spread of static returns is 6 mm per beam at the
   median, 12 mm at the 95th percentile, 33 mm at most) is foreground. Everything else that
   returned is static (-1), every beam without a return is -2.
3. **Objects.** The foreground returns of a scan, as points of :meth:`Scan.points_global` with
   pose ``[0, 0, 0]``, are grouped by single-linkage Euclidean clustering in 2D with
   ``cluster_distance`` (0.5 m, so that a person's two legs form one object even when a
   background beam lies between them). Objects of fewer than ``min_beams`` (3) beams are noise:
   their beams are labelled static.
4. **Tracks and speed.** Objects are associated scan to scan with the tracks seen in the last
   ``max_missed + 1`` scans, nearest centroid first (greedy over all pairs by distance), within a
   gate of ``max(gate, max_speed * dt)`` metres (0.6 m at 10 Hz; the second term keeps slow logs
   such as the simulator's 2 Hz ones trackable); an unmatched object starts a new track. The
   track id is the mover id. A track's velocity at a scan is the least-squares slope of its
   hit centroid against time over its observations within ``speed_window`` (3) scans either
   side; with fewer than ``min_fit`` (3) observations there, the velocity is 0 (a blob seen in
   one or two scans is more likely noise, and two centroids of a partly seen person give
   speeds of several m/s). Every track is a mover of kind ``"person"``; its state in a scan
   is its hit centroid (``pose`` = [cx, cy, heading of the velocity], ``hit_centroid`` = the
   same point, ``hits`` = the object's beams). A scan lists only the movers seen in it. The
   scoring rule then counts those faster than 0.2 m/s with at least 5 hits, as for the
   simulator's truth, so people standing still are non-counted movers.

Known limitations (this is a heuristic labelling, not hand labels):

* A person who stands still on a beam in a good part of the log (>= ``min_support`` of the
  scans, about 30 s of the 126 s bag) becomes that beam's background: while they stand there,
  they and the people passing behind them are missed; once they leave, the wall behind them
  reads *longer* than background and stays static, so nothing false appears.
* Anything within ``margin`` (0.2 m) in front of a static surface is missed: a person brushing
  a wall, or a foot next to a table leg. Shadows do not count: a return is never foreground for
  being *longer* than the background.
* A surface that returns only part of the time in front of a farther one is taken for
  movers: glass (on the simulator's ``glass-wall``, 2 of 3 beams labelled mover are returns
  from the pane), or, on the bag, a dark object about 5 m away on otherwise open beams that
  returns in a few % of the scans and gives one-scan blobs of 3-5 beams (standing,
  non-counted movers). Spurious returns are never labelled -3 (the simulator's glass label).
* Speeds are smoothed over +-``speed_window`` scans, so a mover that turns back sharply reads
  slow for a few scans around the turn (on the simulator's ``wall-walker``, whose walkers
  reverse at once, 2-3 of about 115 counted mover-scans are missed this way).
* Clusters are not classified: a door that swings, a chair that is pushed, or a bag put down
  becomes a "person" track; whether it counts depends only on its speed.
* Two people closer than ``cluster_distance`` form one object, and a person whose legs are
  farther apart than that forms two; tracks swap or restart when people cross or are occluded
  for more than ``max_missed`` scans, so track ids are only roughly identities.
* ``pose`` is the hit centroid, not the body centre: the laser sees the near side of a person,
  about a leg radius (0.1 m) in front of their centre.
* Speeds come from hit centroids, which jitter with the legs' swing: a track near 0.2 m/s may
  flip between counted and non-counted from scan to scan. Speeds at a track's ends use a
  one-sided window.
* The sensor must truly be stationary; a log whose poses move more than 5 cm or 0.02 rad is
  refused (``check_stationary=False`` labels it anyway, in the laser frame, which is then wrong).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.io.datasets import Dataset, Scan, open_dataset
from dynslam.io.outputs import write_text

__all__ = [
    "LABELLING_METHOD",
    "BackgroundModel",
    "LabelSummary",
    "background_model",
    "cluster_points",
    "foreground_mask",
    "label_stationary",
    "write_labels",
]

#: Format tag of the truth files written here (that of the simulator's truth).
TRUTH_FORMAT = "dynslam-truth/1"
#: Name of the method in a truth file's ``labelling`` section.
LABELLING_METHOD = "dynslam.eval.labels/1: per-beam background of a stationary laser"

# Labels below zero, as in the simulator's truth.
_STATIC = -1
_NO_RETURN = -2
# What the scoring rule counts (dynslam.eval.detections.score's defaults), for the summary.
_COUNTED_SPEED = 0.2
_COUNTED_HITS = 5
# The most a stationary log's poses may move before it is refused.
_STATIONARY_XY = 0.05
_STATIONARY_THETA = 0.02


@dataclass(frozen=True)
class BackgroundModel:
    """The static surface along each beam of a stationary laser (arrays of shape (beams,))."""

    #: Background range per beam in metres; ``range_max`` for open beams.
    ranges: np.ndarray
    #: True where the beam has no static surface (background = ``range_max``).
    open: np.ndarray
    #: Fraction of all scans whose return lies in the beam's densest window (the static surface).
    support: np.ndarray
    #: Robust spread (1.4826 x median absolute deviation) of the static returns; NaN when open.
    spread: np.ndarray
    #: Fraction of scans with a valid return of the beam.
    valid_fraction: np.ndarray
    #: The sensor's range_max, the background of open beams.
    range_max: float


def background_model(
    ranges: np.ndarray,
    valid: np.ndarray,
    range_max: float,
    *,
    window: float = 0.1,
    min_support: float = 0.25,
) -> BackgroundModel:
    """The per-beam background of ``ranges`` (scans, beams) with its ``valid`` mask.

    Per beam, the densest window of ``[r - window, r + window]`` over the beam's valid returns
    is found; when it holds returns of at least ``min_support`` of the scans, the background is
    the median of those returns, else the beam is open (``range_max``). See the module docstring.
    """
    ranges = np.asarray(ranges, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if ranges.ndim != 2 or valid.shape != ranges.shape:
        raise DynslamError(f"ranges {ranges.shape} and valid {valid.shape} must be equal 2-D")
    if not (window > 0 and 0 < min_support <= 1):
        raise DynslamError(
            f"window must be > 0 and min_support in (0, 1], got {window}, {min_support}"
        )
    scans, beams = ranges.shape
    background = np.full(beams, float(range_max))
    is_open = np.ones(beams, dtype=bool)
    support = np.zeros(beams)
    spread = np.full(beams, np.nan)
    for b in range(beams):
        values = np.sort(ranges[valid[:, b], b])
        if values.size == 0:
            continue
        lo = np.searchsorted(values, values - window, side="left")
        hi = np.searchsorted(values, values + window, side="right")
        best = int(np.argmax(hi - lo))
        support[b] = (hi[best] - lo[best]) / scans
        if support[b] >= min_support:
            surface = values[lo[best] : hi[best]]
            background[b] = float(np.median(surface))
            is_open[b] = False
            spread[b] = 1.4826 * float(np.median(np.abs(surface - background[b])))
    return BackgroundModel(
        ranges=background,
        open=is_open,
        support=support,
        spread=spread,
        valid_fraction=valid.mean(axis=0) if scans else np.zeros(beams),
        range_max=float(range_max),
    )


def foreground_mask(
    ranges: np.ndarray, valid: np.ndarray, model: BackgroundModel, margin: float
) -> np.ndarray:
    """Valid returns shorter than their beam's background by more than ``margin``."""
    with np.errstate(invalid="ignore"):
        return np.asarray(valid, dtype=bool) & (
            np.asarray(ranges, dtype=np.float64) < model.ranges - margin
        )


def cluster_points(points: np.ndarray, distance: float) -> np.ndarray:
    """Single-linkage clusters of ``points`` (m, 2): a cluster index per point, 0, 1, ...

    Two points are in one cluster when a chain of points, each within ``distance`` of the next,
    joins them. Clusters are numbered in the order of their first point.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    m = len(points)
    labels = np.full(m, -1, dtype=np.int64)
    if m == 0:
        return labels
    diff = points[:, None, :] - points[None, :, :]
    near = np.einsum("ijk,ijk->ij", diff, diff) <= distance * distance
    cluster = 0
    for start in range(m):
        if labels[start] >= 0:
            continue
        labels[start] = cluster
        stack = [start]
        while stack:
            i = stack.pop()
            for j in np.flatnonzero(near[i] & (labels < 0)):
                labels[j] = cluster
                stack.append(int(j))
        cluster += 1
    return labels


@dataclass
class _Object:
    beams: np.ndarray
    centroid: np.ndarray


@dataclass
class _Track:
    id: int
    last_scan: int
    last_stamp: float
    last_centroid: np.ndarray
    # (scan index, stamp, centroid, hits) per observation, in scan order.
    observations: list[tuple[int, float, np.ndarray, int]]


def _velocity(
    observations: list[tuple[int, float, np.ndarray, int]], at: int, window: int, min_fit: int
) -> np.ndarray:
    """Least-squares slope of the centroid against time over observations within ``window``
    scans of scan ``at``; zero when fewer than ``min_fit`` (at least 2) observations are there."""
    near = [(t, c) for s, t, c, _ in observations if abs(s - at) <= window]
    if len(near) < max(2, min_fit):
        return np.zeros(2)
    t = np.array([n[0] for n in near])
    c = np.array([n[1] for n in near])
    t = t - t.mean()
    denominator = float(t @ t)
    if denominator <= 0:
        return np.zeros(2)
    return (t @ (c - c.mean(axis=0))) / denominator


@dataclass(frozen=True)
class LabelSummary:
    """What :func:`write_labels` wrote and the counts behind it."""

    source: str
    truth_path: str
    scans: int
    beams: int
    #: Beams with a static surface / open beams (background ``range_max``).
    static_beams: int
    open_beams: int
    #: Median and 95th percentile over static beams of the robust spread of static returns (m);
    #: None without static beams.
    noise_median: float | None
    noise_p95: float | None
    #: Median and largest fraction of scans in which a static beam is occluded; None without
    #: static beams.
    occlusion_median: float | None
    occlusion_max: float | None
    #: Beams labelled as a mover, summed over the scans.
    mover_beams: int
    #: Tracks (= movers of the movers table), and those counted in at least one scan.
    tracks: int
    moving_tracks: int
    #: Mover states over all scans, and those counted by the scoring rule (> 0.2 m/s, >= 5 hits).
    mover_scans: int
    counted_mover_scans: int
    #: Scans with at least one counted mover.
    scans_with_counted: int

    def to_dict(self) -> dict[str, Any]:
        """The summary as plain JSON-serialisable data."""
        return asdict(self)

    def format_table(self) -> str:
        """A short human-readable summary."""
        def figure(value: float | None, scale: float) -> str:
            return "-" if value is None else f"{value * scale:.1f}"

        return "\n".join(
            [
                f"labelled   {self.source} -> {self.truth_path}",
                f"scans      {self.scans} of {self.beams} beams",
                f"background {self.static_beams} static beams, {self.open_beams} open; noise "
                f"{figure(self.noise_median, 1000)} mm median, {figure(self.noise_p95, 1000)} mm "
                f"p95; occluded in {figure(self.occlusion_median, 100)} % of scans median, "
                f"{figure(self.occlusion_max, 100)} % max",
                f"movers     {self.tracks} tracks ({self.moving_tracks} ever counted), "
                f"{self.mover_beams} mover beams",
                f"counted    {self.counted_mover_scans} mover-scans in {self.scans_with_counted} "
                f"scans (of {self.mover_scans} mover-scans)",
            ]
        )


def _scans_of(
    source: Dataset | str | PathLike[str] | Iterable[Scan],
    dataset_options: Mapping[str, Any] | None,
) -> tuple[list[Scan], str, str]:
    """The scans, the scenario name and the source's description."""
    if isinstance(source, (str, PathLike)):
        dataset = open_dataset(source, **dict(dataset_options or {}))
        return list(dataset), dataset.name, str(dataset.path)
    if isinstance(source, Dataset):
        return list(source), source.name, str(source.path)
    scans = list(source)
    return scans, "scans", "<scans>"


def _check_scans(scans: list[Scan], where: str, check_stationary: bool) -> None:
    if not scans:
        raise DynslamError(f"{where}: no laser scans")
    beams = len(scans[0])
    for scan in scans:
        if len(scan) != beams:
            raise DynslamError(
                f"{scan.origin or where}: {len(scan)} beams, but the first scan has {beams}; "
                "a per-beam background needs scans of equal size"
            )
    if check_stationary:
        poses = np.array([s.pose for s in scans if s.pose is not None]).reshape(-1, 3)
        if len(poses):
            d_xy = float(np.max(np.hypot(*(poses[:, :2] - poses[0, :2]).T)))
            d_theta = float(
                np.max(np.abs((poses[:, 2] - poses[0, 2] + math.pi) % (2 * math.pi) - math.pi))
            )
            if d_xy > _STATIONARY_XY or d_theta > _STATIONARY_THETA:
                raise DynslamError(
                    f"{where}: the laser moves ({d_xy:.3f} m, {d_theta:.3f} rad from its first "
                    "pose); background labelling needs a stationary sensor "
                    "(check_stationary=False labels it anyway)"
                )


def _round(values: Iterable[float], digits: int = 6) -> list[float]:
    return [round(float(v), digits) for v in values]


def _json_number(value: float, digits: int = 6) -> float | None:
    """``value`` rounded, or None when it is not finite (JSON has no infinity)."""
    return round(float(value), digits) if math.isfinite(value) else None


def label_stationary(
    dataset_or_path: Dataset | str | PathLike[str] | Iterable[Scan],
    *,
    margin: float = 0.2,
    min_beams: int = 3,
    window: float = 0.1,
    min_support: float = 0.25,
    cluster_distance: float = 0.5,
    gate: float = 0.6,
    max_speed: float = 2.5,
    max_missed: int = 2,
    speed_window: int = 3,
    min_fit: int = 3,
    check_stationary: bool = True,
    scenario: str | None = None,
    dataset_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The truth dict (``dynslam-truth/1``) of a stationary laser's log, labelled by background.

    ``dataset_or_path`` is a log path (opened with :func:`~dynslam.io.datasets.open_dataset` and
    ``dataset_options``), a :class:`~dynslam.io.datasets.Dataset`, or an iterable of
    :class:`~dynslam.io.datasets.Scan`. Parameters (module docstring for the method):

    - ``margin``: how much shorter than the background a return must be to be foreground (m);
    - ``min_beams``: objects of fewer foreground beams are noise and labelled static;
    - ``window``, ``min_support``: half-width (m) and least fraction of scans of a beam's
      static surface;
    - ``cluster_distance``: single-linkage distance of the points of one object (m);
    - ``gate``, ``max_speed``: association gate ``max(gate, max_speed * dt)`` (m, m/s);
    - ``max_missed``: scans a track may go unseen and still be continued;
    - ``speed_window``: scans either side of the least-squares velocity fit;
    - ``min_fit``: fewest observations of the track in that window for a velocity (else 0);
    - ``check_stationary``: refuse a log whose poses move (see the module docstring);
    - ``scenario``: the truth's ``scenario``; default the log's name (its file stem).

    Poses are all ``[0, 0, 0]``: the truth's global frame is the laser frame. The truth holds a
    ``labelling`` section with the method, these parameters, the measured background statistics
    and counts; :func:`dynslam.eval.detections.load_truth` ignores it.
    """
    if not (margin >= 0 and window > 0 and cluster_distance > 0 and gate > 0 and max_speed >= 0):
        raise DynslamError(
            "margin, max_speed must be >= 0 and window, cluster_distance, gate > 0; got "
            f"{margin}, {max_speed}, {window}, {cluster_distance}, {gate}"
        )
    if min_beams < 1 or max_missed < 0 or speed_window < 1:
        raise DynslamError(
            "min_beams and speed_window must be >= 1 and max_missed >= 0; got "
            f"{min_beams}, {speed_window}, {max_missed}"
        )
    scans, name, where = _scans_of(dataset_or_path, dataset_options)
    _check_scans(scans, where, check_stationary)
    n_scans, n_beams = len(scans), len(scans[0])
    ranges = np.stack([s.ranges for s in scans])
    valid = np.stack([s.valid for s in scans])
    range_max = float(min(s.range_max for s in scans))
    range_min = float(max(s.range_min for s in scans))
    model = background_model(ranges, valid, range_max, window=window, min_support=min_support)
    foreground = foreground_mask(ranges, valid, model, margin)
    origin = [0.0, 0.0, 0.0]

    labels = np.where(valid, _STATIC, _NO_RETURN).astype(np.int64)
    tracks: list[_Track] = []
    # Per scan: (track id, object) of the objects seen.
    seen: list[list[tuple[int, _Object]]] = []
    small_objects = 0
    for k, scan in enumerate(scans):
        points, beam_of_point, _ = _core.scan_to_points(
            scan.ranges, scan.angles, origin, scan.range_min, scan.range_max
        )
        beam_of_point = np.asarray(beam_of_point, dtype=np.int64)
        keep = foreground[k, beam_of_point]
        fg_points, fg_beams = np.asarray(points)[keep], beam_of_point[keep]
        cluster = cluster_points(fg_points, cluster_distance)
        objects = []
        for c in range(int(cluster.max()) + 1 if cluster.size else 0):
            member = cluster == c
            if np.count_nonzero(member) < min_beams:
                small_objects += 1
                continue
            objects.append(_Object(beams=fg_beams[member], centroid=fg_points[member].mean(axis=0)))

        # Greedy nearest-first association with the recently seen tracks.
        candidates = [t for t in tracks if k - t.last_scan <= max_missed + 1]
        pairs = []
        for o_index, obj in enumerate(objects):
            for t_index, candidate in enumerate(candidates):
                distance = float(np.hypot(*(obj.centroid - candidate.last_centroid)))
                if distance <= max(gate, max_speed * (scan.stamp - candidate.last_stamp)):
                    pairs.append((distance, o_index, t_index))
        pairs.sort()
        assigned: dict[int, _Track] = {}
        used: set[int] = set()
        for _, o_index, t_index in pairs:
            if o_index not in assigned and t_index not in used:
                assigned[o_index] = candidates[t_index]
                used.add(t_index)
        in_scan = []
        for o_index, obj in enumerate(objects):
            track = assigned.get(o_index)
            if track is None:
                track = _Track(len(tracks), k, scan.stamp, obj.centroid, [])
                tracks.append(track)
            track.last_scan, track.last_stamp, track.last_centroid = k, scan.stamp, obj.centroid
            track.observations.append((k, scan.stamp, obj.centroid, len(obj.beams)))
            labels[k, obj.beams] = track.id
            in_scan.append((track.id, obj))
        seen.append(sorted(in_scan, key=lambda item: item[0]))

    records = []
    counted = counted_scans = mover_scans = 0
    moving_tracks: set[int] = set()
    for k, scan in enumerate(scans):
        states = []
        scan_counted = 0
        for track_id, obj in seen[k]:
            velocity = _velocity(tracks[track_id].observations, k, speed_window, min_fit)
            speed = float(np.hypot(*velocity))
            heading = math.atan2(velocity[1], velocity[0]) if speed > 0 else 0.0
            hits = len(obj.beams)
            centroid = _round(obj.centroid)
            states.append(
                {
                    "id": track_id,
                    "pose": [*centroid, round(heading, 6)],
                    "velocity": _round(velocity),
                    "speed": round(speed, 6),
                    "hits": hits,
                    "hit_centroid": centroid,
                }
            )
            if speed > _COUNTED_SPEED and hits >= _COUNTED_HITS:
                scan_counted += 1
                moving_tracks.add(track_id)
        mover_scans += len(states)
        counted += scan_counted
        counted_scans += scan_counted > 0
        records.append(
            {
                "scan": k,
                "stamp": scan.stamp,
                "pose": list(origin),
                "labels": labels[k].tolist(),
                "movers": states,
            }
        )

    stamps = np.array([s.stamp for s in scans])
    interval = float(np.median(np.diff(stamps))) if n_scans > 1 else 0.0
    angles = scans[0].angles
    static = ~model.open
    spread = model.spread[static]
    occlusion = foreground[:, static].mean(axis=0) if n_scans else np.zeros(0)

    def stats(values: np.ndarray) -> dict[str, float | None]:
        if values.size == 0:
            return {"median": None, "p95": None, "max": None}
        return {
            "median": round(float(np.median(values)), 6),
            "p95": round(float(np.percentile(values, 95)), 6),
            "max": round(float(np.max(values)), 6),
        }

    return {
        "format": TRUTH_FORMAT,
        "scenario": scenario if scenario is not None else name,
        "seed": 0,
        "lidar": {
            "start_angle": float(angles[0]),
            "step": float(angles[1] - angles[0]) if n_beams > 1 else 0.0,
            "beams": n_beams,
            "range_min": _json_number(range_min),
            "range_max": _json_number(range_max),
            "rate_hz": 1.0 / interval if interval > 0 else 0.0,
            "scan_interval": interval,
        },
        "movers": [
            {
                "id": t.id,
                "kind": "person",
                "name": f"track {t.id}",
                "first_scan": t.observations[0][0],
                "last_scan": t.observations[-1][0],
                "observations": len(t.observations),
            }
            for t in tracks
        ],
        "scans": records,
        "labelling": {
            "method": LABELLING_METHOD,
            "source": where,
            "frame": "laser: every pose is [0, 0, 0], the global frame is the laser frame",
            "parameters": {
                "margin": margin,
                "min_beams": min_beams,
                "window": window,
                "min_support": min_support,
                "cluster_distance": cluster_distance,
                "gate": gate,
                "max_speed": max_speed,
                "max_missed": max_missed,
                "speed_window": speed_window,
                "min_fit": min_fit,
            },
            "background": {
                "static_beams": int(np.count_nonzero(static)),
                "open_beams": int(np.count_nonzero(model.open)),
                "noise": stats(spread),
                "occlusion": stats(occlusion),
                "ranges": [_json_number(r, 4) for r in model.ranges],
                "open": model.open.tolist(),
                "support": _round(model.support, 4),
            },
            "counts": {
                "scans": n_scans,
                "beams": n_beams,
                "foreground_beams": int(np.count_nonzero(foreground)),
                "mover_beams": int(np.count_nonzero(labels >= 0)),
                "small_objects_dropped": small_objects,
                "tracks": len(tracks),
                "moving_tracks": len(moving_tracks),
                "mover_scans": mover_scans,
                "counted_mover_scans": counted,
                "scans_with_counted": counted_scans,
            },
        },
    }


def write_labels(
    path_in: str | PathLike[str], path_out: str | PathLike[str], **options: Any
) -> LabelSummary:
    """Label the stationary log at ``path_in`` (:func:`label_stationary` with ``options``) and
    write the truth JSON to ``path_out``; a directory there gets ``NAME.truth.json`` inside.

    Returns the counts of the labelling. The file is written only once labelling succeeded.
    """
    truth = label_stationary(path_in, **options)
    out = Path(path_out)
    if out.is_dir():
        out = out / f"{truth['scenario']}.truth.json"
    # Written whole or not at all: a full disk keeps the previous truth file.
    write_text(out, json.dumps(truth, separators=(",", ":"), allow_nan=False))
    background = truth["labelling"]["background"]
    counts = truth["labelling"]["counts"]

    def figure(section: str, key: str) -> float | None:
        value = background[section][key]
        return None if value is None else float(value)

    return LabelSummary(
        source=truth["labelling"]["source"],
        truth_path=str(out),
        scans=counts["scans"],
        beams=counts["beams"],
        static_beams=background["static_beams"],
        open_beams=background["open_beams"],
        noise_median=figure("noise", "median"),
        noise_p95=figure("noise", "p95"),
        occlusion_median=figure("occlusion", "median"),
        occlusion_max=figure("occlusion", "max"),
        mover_beams=counts["mover_beams"],
        tracks=counts["tracks"],
        moving_tracks=counts["moving_tracks"],
        mover_scans=counts["mover_scans"],
        counted_mover_scans=counts["counted_mover_scans"],
        scans_with_counted=counts["scans_with_counted"],
    )
