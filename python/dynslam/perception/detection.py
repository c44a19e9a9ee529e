"""Dynamic-object detection and tracking: a thin layer over the Rust core's detector.

:class:`Detector` takes scans one at a time (``update(scan, pose)``); :func:`detect` runs it over
a whole log. The method, its modes and its parameters are documented on :class:`DetectorConfig`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.io.config import read_config
from dynslam.io.datasets import Scan

__all__ = ["DetectionRun", "Detector", "DetectorConfig", "DynamicObject", "TrackerConfig", "detect_log"]


@dataclass
class TrackerConfig:
    """Parameters of the tracker (a constant-velocity Kalman filter per track)."""

    #: Standard deviation of a measured object centre (m).
    measurement_std: float = 0.08
    #: White-acceleration process noise (m/s²).
    accel_std: float = 1.5
    #: Chi-square gate on the Mahalanobis distance of a measurement to a track (2 dof; 99 %).
    gate: float = 9.21
    #: Hard cap on the distance of a measurement to a track's prediction (m).
    max_gate_distance: float = 1.5
    #: Fastest object tracked (m/s); widens the hard cap to max_speed × dt at slow scan rates.
    max_speed: float = 3.5
    #: Updates a track needs within ``confirm_window`` scans of its birth to be confirmed.
    confirm_hits: int = 3
    #: Scans from birth in which a track must gather ``confirm_hits`` updates.
    confirm_window: int = 4
    #: Seconds without an update before a confirmed track is deleted.
    max_coast: float = 0.8
    #: Seconds without an update before an unconfirmed track is deleted.
    tentative_max_coast: float = 0.3
    #: Prior standard deviation of a new track's velocity (m/s).
    initial_velocity_std: float = 1.5
    #: Seconds a confirmed track's hits must span before its velocity is reported (the filter's
    #: settling time at 10 Hz).
    velocity_settle: float = 0.6


@dataclass
class DetectorConfig:
    """Parameters of the detector. The defaults are those of the Rust core (a test keeps them so).

    ``mode = "literal"`` runs exactly the paper's Algorithm 1: of three consecutive scans C, A, B,
    cluster A and B, match B's segments to A's by the seven eigenvalue features, and report every
    unmatched B segment whose box holds no point of C. ``mode = "default"`` runs the improved
    method: comparison scans chosen by elapsed time, a visibility test (an earlier beam passed
    through the point) in place of the box test, clustering of only the points with that
    evidence, and in-place matching against the previous segments.
    """

    #: "default" (improved) or "literal" (the paper's steps).
    mode: Literal["default", "literal"] = "default"
    #: Euclidean clustering tolerance of scan segments (m).
    cluster_tolerance: float = 0.3
    #: Fewest points of a segment.
    min_points: int = 3
    #: Most points of a segment.
    max_points: int = 5000
    #: Largest distance between the seven features of matching segments.
    feature_threshold: float = 0.1
    #: Default mode: clustering tolerance of moving points into objects (m); joins two legs.
    object_tolerance: float = 0.5
    #: Default mode: fewest points of an object.
    min_object_points: int = 3
    #: Default mode: largest box diagonal of an object (m); longer things are structure.
    max_object_extent: float = 2.5
    #: Default mode: range tolerance (m) within which an earlier beam "ended at" a point.
    free_margin: float = 0.15
    #: Default mode: target ages (s) of the comparison scans.
    comparison_ages: list[float] = field(default_factory=lambda: [0.3, 0.6, 1.0, 1.6])
    #: Default mode: oldest comparison scan (s).
    max_comparison_age: float = 2.5
    #: Default mode: a beam without a return saw free space up to the maximum range.
    no_return_is_free: bool = True
    #: Default mode: an object that matches a previous segment within this distance (m) stayed put.
    match_gate: float = 0.05
    #: Default mode: fewest neighbouring beams in a run of moving points (flicker rarely fills two).
    min_run: int = 2
    #: Default mode: smallest share of the beams across an object's span that return from it.
    min_fill: float = 0.25
    #: Default mode: how far back (s) a place seen occupied before it was seen free is flicker.
    flicker_window: float = 5.0
    #: Default mode: range tolerance (m) of "seen occupied" in the flicker test.
    flicker_margin: float = 0.06
    #: Default mode: separate earlier runs of "seen occupied" that make a place flicker.
    flicker_blocks: int = 2
    #: Default mode: fewest kept scans that must have seen a moving point's place free.
    min_free_scans: int = 2
    #: Default mode: largest share of the kept scans that saw a moving point's place that may have
    #: seen it occupied: a walker holds a place for a few scans, a wall for most of them.
    static_share: float = 0.3
    #: Default mode: seconds after which a walker has left the place it held (0.4 m at 0.4 m/s); a
    #: place only no-return beams showed free must not have returned in the kept scans older.
    self_clearance: float = 1.0
    #: Default mode: range standard deviation at zero range (m); LD-OEM 1000 data sheet ±25 mm,
    #: Hokuyo UTM-30LX characterisations 10-30 mm.
    range_noise: float = 0.02
    #: Default mode: growth of the range standard deviation per metre of range (1 %).
    range_noise_per_m: float = 0.01
    #: Default mode: position error (m, 1 sigma) between a scan and its comparison scans.
    pose_noise_xy: float = 0.03
    #: Default mode: heading error (rad, 1 sigma) between them, and scan skew while turning.
    pose_noise_theta: float = 0.01
    #: Default mode: standard deviations of the free-space test's margins.
    noise_sigmas: float = 3.0
    #: Default mode: an object is reported once its track is confirmed and has travelled this far
    #: (m), then for the track's life; wall fragments flicker in place, people walk away. 0: all.
    min_travel: float = 0.0
    #: Default mode: seconds of later scans that decide each object before it is reported
    #: (recorded logs): an object whose place those scans keep hitting for half the lag or more
    #: stays (a surface come into view, a person standing); a walker at 0.2 m/s or more has left
    #: it by then. Objects then come ``lag`` s late with their own scan's index;
    #: :meth:`Detector.finish` gives the last ones. 0 decides at once, as a robot acting on what
    #: it sees must (the closed loop and ``live`` use 0).
    lag: float = 3.0
    #: Default mode: a walking track (confirmed, speed known and >= ``continue_speed``, travelled
    #: farther than the gate) keeps its
    #: object where the free-space test missed it: the scan's segment nearest its prediction,
    #: within this distance (m), no larger than ``continue_extent`` and not continuing a surface.
    #: 0: off (the closed loop and ``live`` use 0).
    continue_gate: float = 0.4
    #: Default mode: slowest track (m/s) whose object ``continue_gate`` keeps.
    continue_speed: float = 0.3
    #: Default mode: largest box diagonal (m) of a segment ``continue_gate`` keeps.
    continue_extent: float = 1.0
    #: Default mode: largest share of a scan's returns that the scan before it may have seen
    #: through before the two disagree on the pose, not on what moved (movers are a minority of
    #: a view: under 0.27 on the real logs with sound poses; a wrong scan match puts half a scan
    #: there). Such a scan is a pose break: no objects, and history and tracks before it are
    #: dropped (:attr:`Detector.pose_breaks`). 1: off.
    max_see_through: float = 0.4
    #: Default mode: seconds of scans after which a beam that has returned in none of them is
    #: blind (a sector the robot's own body, a mount or a cover blocks reads "no return" in
    #: every scan): the free-space test does not ask it until it returns
    #: (:attr:`Detector.blind_beams`). A beam into open space returns nothing too, hence the
    #: watch. 0: off.
    blind_after: float = 30.0
    #: Tracking of the detected objects.
    tracking: TrackerConfig = field(default_factory=TrackerConfig)

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a plain dict (nested for ``tracking``)."""
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """The parameters as the JSON the Rust core reads; a NaN or infinite value is an error
        naming its field (JSON has no NaN, and the core would only see a syntax error)."""

        def check(data: dict[str, Any], prefix: str) -> None:
            for key, value in data.items():
                if isinstance(value, dict):
                    check(value, f"{prefix}{key}.")
                elif isinstance(value, float) and not math.isfinite(value):
                    raise DynslamError(f"detector config: {prefix}{key} = {value} is not a finite number")

        data = self.to_dict()
        check(data, "")
        return json.dumps(data)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "detector config") -> DetectorConfig:
        """A configuration from a dict; unknown keys raise an error naming them and ``source``."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise DynslamError(f"{source}: unknown detector parameter(s) {', '.join(unknown)}")
        values = dict(data)
        tracking = values.pop("tracking", {})
        if not isinstance(tracking, dict):
            raise DynslamError(f"{source}: [tracking] must be a table")
        tknown = {f.name for f in dataclasses.fields(TrackerConfig)}
        tunknown = sorted(set(tracking) - tknown)
        if tunknown:
            raise DynslamError(f"{source}: unknown tracking parameter(s) {', '.join(tunknown)}")
        config = cls(**values, tracking=TrackerConfig(**tracking))
        config.validate(source)
        return config

    @classmethod
    def from_toml(cls, path: str | Path) -> DetectorConfig:
        """A configuration from a TOML file (keys as the fields; a ``[tracking]`` table); a file
        that is not UTF-8, malformed TOML or a bad value raises :class:`DynslamError` naming the
        file and the key."""
        return cls.from_dict(read_config(path, cls, "detector config"), str(path))

    def validate(self, source: str = "detector config") -> None:
        """Raises :class:`DynslamError` naming the first bad field (checked by the core)."""
        _core.Detector(self.to_json(), source)


@dataclass
class DynamicObject:
    """A detected dynamic object."""

    #: Its points in the global frame, (k, 2).
    points: np.ndarray
    #: [xmin, ymin, xmax, ymax].
    bbox: tuple[float, float, float, float]
    #: ((xmin+xmax)/2, (ymin+ymax)/2).
    center: tuple[float, float]
    #: Stamp of the scan.
    stamp: float
    #: Index of the scan in its log.
    scan_index: int
    #: Track id.
    track: int | None
    #: Whether the track is confirmed.
    confirmed: bool
    #: Track velocity (m/s), once the track has one.
    velocity: tuple[float, float] | None
    #: Indices into its scan's ranges of the beams whose returns lie in ``bbox``, and (default
    #: mode, objects of the free-space test) those of the scan's segments of at most
    #: ``max_object_extent`` that reach into it, the rest of the body (int64): the returns a map
    #: leaves out.
    beams: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def speed(self) -> float | None:
        """Speed in m/s."""
        return None if self.velocity is None else float(np.hypot(*self.velocity))

    @property
    def speed_kmh(self) -> float | None:
        """Speed in km/h, as the paper reports it."""
        s = self.speed
        return None if s is None else s * 3.6

    def to_record(self) -> dict[str, Any]:
        """The object in the JSON Lines schema of ``dynslam eval``."""
        return {
            "scan": self.scan_index,
            "stamp": self.stamp,
            "center": list(self.center),
            "bbox": list(self.bbox),
            "points": int(len(self.points)),
            "track": self.track,
            "velocity": None if self.velocity is None else list(self.velocity),
        }


def _objects(raw: list[dict[str, Any]]) -> list[DynamicObject]:
    return [
        DynamicObject(
            points=o["points"], bbox=tuple(o["bbox"]), center=tuple(o["center"]),
            stamp=o["stamp"], scan_index=o["scan"], track=o["track"],
            confirmed=o["confirmed"], velocity=None if o["velocity"] is None else tuple(o["velocity"]),
            beams=o["beams"],
        )
        for o in raw
    ]


class Detector:
    """Streaming detector and tracker: ``update(scan, pose)`` for each scan in time order."""

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        self._core = _core.Detector(self.config.to_json(), "detector config")
        #: Seconds spent in detection and tracking (not in reading scans).
        self.busy_seconds = 0.0
        self.cycles = 0

    def update(self, scan: Scan, pose: np.ndarray | None = None) -> list[DynamicObject]:
        """The dynamic objects of ``scan`` seen from laser ``pose`` (default: the scan's own); with
        ``config.lag``, those of the scans ``lag`` seconds back (``scan_index`` says which)."""
        use = scan.pose if pose is None else np.asarray(pose, dtype=np.float64)
        if use is None:
            raise DynslamError(f"{scan.origin or 'scan'}: no pose for detection (pass one)")
        t0 = time.perf_counter()
        raw = self._core.update(
            scan.ranges, scan.angles, float(scan.stamp), int(scan.index),
            float(scan.range_min), float(scan.range_max), [float(v) for v in use],
        )
        self.busy_seconds += time.perf_counter() - t0
        self.cycles += 1
        return _objects(raw)

    def finish(self) -> list[DynamicObject]:
        """The objects still waiting for later scans (``config.lag``); call after the last scan."""
        return _objects(self._core.finish())

    def moving_beams(self) -> np.ndarray:
        """Beams of the last scan whose returns lie where earlier scans saw free space.

        The evidence of motion before clustering: returns too sparse to make an object (a person
        seen by one beam at 20 m) are among them. Maps leave them out of the occupied cells.
        """
        return self._core.moving_beams()

    @property
    def pose_breaks(self) -> int:
        """Scans so far that disagreed with the scan before them on the pose: they gave no
        objects, and nothing before them was compared with what came after
        (``DetectorConfig.max_see_through``)."""
        return int(self._core.pose_breaks)

    @property
    def blind_beams(self) -> int:
        """Beams of the scans so far that have never returned: a sector the robot's own body
        blocks reads "no return" in every scan, which is no evidence of open space, so the
        free-space test does not ask them (until they return)."""
        return int(self._core.blind_beams)

    def tracks(self) -> list[dict[str, Any]]:
        """The live tracks: id, confirmed, position, velocity, speed, speed_kmh, hits."""
        return self._core.tracks()

    def predictions(self, horizon: float, step: float) -> list[tuple[int, np.ndarray]]:
        """Predicted positions of confirmed tracks every ``step`` s up to ``horizon`` s."""
        return self._core.predictions(horizon, step)


@dataclass
class DetectionRun:
    """Totals of :func:`detect`."""

    scans: int = 0
    cycles: int = 0
    objects: int = 0
    tracks: int = 0
    busy_seconds: float = 0.0
    #: Scans that disagreed with the scan before them on the pose (:attr:`Detector.pose_breaks`).
    pose_breaks: int = 0

    @property
    def ms_per_cycle(self) -> float:
        """Detection and tracking time per scan in milliseconds."""
        return 1000.0 * self.busy_seconds / self.cycles if self.cycles else 0.0

    def summary(self) -> dict[str, Any]:
        """The summary line of ``dynslam detect``."""
        return {
            "scans": self.scans, "cycles": self.cycles, "objects": self.objects,
            "tracks": self.tracks, "ms_per_cycle": round(self.ms_per_cycle, 4),
            "pose_breaks": self.pose_breaks,
        }


def detect_log(
    scans: Iterable[Scan],
    config: DetectorConfig | None = None,
    on_objects: Callable[[Scan | None, list[DynamicObject]], None] | None = None,
    fixed_pose: np.ndarray | None = None,
) -> DetectionRun:
    """Detects over ``scans``, calling ``on_objects(scan, objects)`` for each; returns totals.

    ``objects`` are those reported while ``scan`` was processed: with ``config.lag``, of earlier
    scans (each object's ``scan_index`` says which), and after the last scan ``on_objects(None,
    rest)`` reports the objects still waiting.

    ``fixed_pose`` is used for scans without a pose (a stationary sensor whose log has none).
    """
    detector = Detector(config)
    run = DetectionRun()
    tracks: set[int] = set()
    for scan in scans:
        pose = scan.pose if scan.pose is not None else fixed_pose
        objects = detector.update(scan, pose)
        run.scans += 1
        run.objects += len(objects)
        tracks.update(o.track for o in objects if o.track is not None and o.confirmed)
        if on_objects is not None:
            on_objects(scan, objects)
    rest = detector.finish()
    run.objects += len(rest)
    tracks.update(o.track for o in rest if o.track is not None and o.confirmed)
    if on_objects is not None and rest:
        on_objects(None, rest)
    run.cycles = detector.cycles
    run.busy_seconds = detector.busy_seconds
    run.pose_breaks = detector.pose_breaks
    run.tracks = len(tracks)
    return run
