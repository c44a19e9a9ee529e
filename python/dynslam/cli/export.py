"""A dynslam run as a ROS 2 bag that RViz 2 (through ``ros2 bag play``) and Foxglove open.

:func:`export_run` detects and tracks over scans at their laser poses, builds the map without
the moving objects' returns, and :func:`write_run_bag` writes everything with the ``rosbags``
writer (no ROS installation needed):

- ``/scan`` (``sensor_msgs/msg/LaserScan``): every scan as recorded, frame ``laser``;
- ``/tf`` (``tf2_msgs/msg/TFMessage``): ``map`` -> ``laser`` at each scan, from its pose;
- ``/map`` (``nav_msgs/msg/OccupancyGrid``): the map, once, at the first scan's time, with a
  latched (transient local) QoS so that a player republishes it to late subscribers;
- ``/dynslam/detections`` (``visualization_msgs/msg/MarkerArray``): per scan, the box of every
  detected object (coloured by its track) and its track id;
- ``/dynslam/tracks`` (the same type): per scan, each confirmed track in it: its velocity as an
  arrow (where it goes in one second), its path over the last seconds and a label with its speed.

Every marker message starts with a ``DELETEALL`` marker, so a scan's markers replace the scan
before's, and each scan has one message on each marker topic, empty scans included.

The output's name picks the storage (:func:`bag_storage`): ``NAME.mcap`` is one MCAP file (what
Foxglove opens; ``ros2 bag play NAME.mcap``), ``NAME.db3`` one sqlite3 file, and a name without a
suffix a rosbag2 folder (``metadata.yaml`` and ``NAME.db3``, sqlite3: what every ``ros2 bag``
takes). The bag is written under a temporary name beside the output and renamed when complete.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dynslam.errors import DynslamError
from dynslam.io.datasets import Scan
from dynslam.perception.detection import DetectorConfig, DynamicObject, detect_log

__all__ = [
    "DETECTIONS_TOPIC",
    "MAP_TOPIC",
    "SCAN_TOPIC",
    "TF_TOPIC",
    "TRACKS_TOPIC",
    "BagStorage",
    "ExportResult",
    "bag_storage",
    "check_bag_output",
    "export_run",
    "posed_scans",
    "run_log",
    "write_run_bag",
]

SCAN_TOPIC = "/scan"
TF_TOPIC = "/tf"
MAP_TOPIC = "/map"
DETECTIONS_TOPIC = "/dynslam/detections"
TRACKS_TOPIC = "/dynslam/tracks"

BagStorage = Literal["mcap", "sqlite3-file", "sqlite3-folder"]

#: Seconds of a track's path drawn behind it on ``/dynslam/tracks``.
TRAIL_SECONDS = 5.0
#: Largest spread of the beam steps (rad) a LaserScan (one angle_increment) can stand for.
_ANGLE_TOLERANCE = 1e-6
# Track colours (matplotlib's tab10): a track keeps its colour on both marker topics.
_PALETTE = (
    (0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133), (0.090, 0.745, 0.812),
)  # fmt: skip
_UNTRACKED = (0.6, 0.6, 0.6)


def bag_storage(out: str | Path) -> BagStorage:
    """The storage the name ``out`` asks for: ``.mcap`` one MCAP file, ``.db3`` one sqlite3
    file, no suffix a rosbag2 folder (sqlite3); any other suffix raises naming ``out``."""
    suffix = Path(out).suffix.lower()
    if suffix == ".mcap":
        return "mcap"
    if suffix == ".db3":
        return "sqlite3-file"
    if suffix == "":
        return "sqlite3-folder"
    raise DynslamError(
        f"{out}: a ROS 2 bag is NAME.mcap (one MCAP file, as Foxglove opens), NAME.db3 (one "
        f"sqlite3 file) or NAME without a suffix (a rosbag2 folder); not {suffix}"
    )


def check_bag_output(out: str | Path, inputs: Iterable[str | Path | None] = ()) -> BagStorage:
    """Before the work: raises naming ``out`` when it cannot be written (see
    :func:`dynslam.io.outputs.check_outputs`) or is an input; a folder bag must not exist yet (a
    folder is not replaced whole in one step). Returns :func:`bag_storage`."""
    from dynslam.io.outputs import check_outputs

    storage = bag_storage(out)
    path = Path(out)
    if storage == "sqlite3-folder" and (path.exists() or path.is_symlink()):
        raise DynslamError(f"{path}: exists already; a rosbag2 folder is written new, never over another")
    inputs = [Path(p) for p in inputs if p is not None]
    check_outputs([path], inputs)
    for source in inputs:
        # A bag folder is an input whose files (its .db3, .mcap) check_outputs cannot see.
        if source.is_dir() and Path(os.path.realpath(path)).is_relative_to(os.path.realpath(source)):
            raise DynslamError(f"{path}: is inside the input {source}; refusing to write into an input")
    return storage


def run_log(run_or_log: str | Path) -> Path:
    """The log of ``run_or_log``: a log itself (a CARMEN log, a ROS bag, a ROS 2 bag folder, a
    ``.npz`` recording), or a folder ``dynslam sim`` wrote, holding one ``NAME.clf`` (with its
    ``NAME.truth.json``). Raises naming the path when it is neither."""
    path = Path(run_or_log)
    if not path.is_dir() or (path / "metadata.yaml").is_file():
        return path  # open_dataset names a missing path or a wrong format
    logs = sorted(path.glob("*.clf"))
    if len(logs) != 1:
        found = ", ".join(p.name for p in logs) or "none"
        raise DynslamError(
            f"{path}: a folder, but neither a ROS 2 bag (no metadata.yaml) nor a run of "
            f"'dynslam sim' with one NAME.clf (found {found}); name the log itself"
        )
    return logs[0]


def posed_scans(
    scans: Iterable[Scan], poses: str, table: dict[float, np.ndarray] | None = None, source: str = ""
) -> Iterator[Scan]:
    """``scans`` with their laser poses: ``poses`` "log" (the log's own; a scan without one
    raises), "fixed" ([0 0 0], a stationary sensor) or "table" (``table[stamp]``, a poses file
    ``source``; a stamp missing from it raises)."""
    for scan in scans:
        if poses == "fixed":
            scan.pose = np.zeros(3)
        elif poses == "table":
            pose = None if table is None else table.get(scan.stamp)
            if pose is None:
                raise DynslamError(f"{source}: no pose for scan {scan.index} (stamp {scan.stamp})")
            scan.pose = np.asarray(pose, dtype=np.float64)
        elif scan.pose is None:
            raise DynslamError(
                f"{scan.origin or 'scan'}: scan {scan.index} has no pose; for a stationary sensor "
                "use --poses fixed"
            )
        yield scan


@dataclass
class ExportResult:
    """What :func:`export_run` wrote."""

    out: Path
    storage: BagStorage
    scans: int
    objects: int
    tracks: int
    #: Messages per topic.
    messages: dict[str, int] = field(default_factory=dict)
    #: (height, width) of the map, or None without one.
    map_shape: tuple[int, int] | None = None
    bytes: int = 0

    def summary(self) -> dict[str, Any]:
        """The one-line JSON summary of ``dynslam export``."""
        return {
            "out": str(self.out),
            "storage": self.storage,
            "scans": self.scans,
            "objects": self.objects,
            "tracks": self.tracks,
            "messages": dict(self.messages),
            "map_shape": None if self.map_shape is None else list(self.map_shape),
            "bytes": self.bytes,
        }


def export_run(
    out: str | Path,
    scans: Sequence[Scan],
    *,
    detector_config: DetectorConfig | None = None,
    with_map: bool = True,
    resolution: float = 0.05,
    max_map_cells: int | None = None,
    laser_frame: str = "laser",
) -> ExportResult:
    """Detect and track over ``scans`` (each with its laser pose in the map frame, in time
    order), build the map without the moving objects (unless not ``with_map``) and write the
    bag ``out`` (:func:`write_run_bag`)."""
    from dynslam.io.mapfiles import crop_map
    from dynslam.perception.occupancy import DEFAULT_MAX_MAP_CELLS, build_map

    scans = list(scans)
    if not scans:
        raise DynslamError(f"{out}: no scans to export")
    poses = [np.asarray(s.pose, dtype=np.float64) for s in scans]
    objects: list[DynamicObject] = []
    run = detect_log(scans, detector_config, on_objects=lambda _scan, found: objects.extend(found))
    grid = None
    if with_map:
        built, _stats = build_map(
            scans, poses, resolution=resolution, remove_dynamic=True, detector_config=detector_config,
            max_cells=DEFAULT_MAX_MAP_CELLS if max_map_cells is None else max_map_cells,
        )
        grid = crop_map(built)
    counts = write_run_bag(out, scans, poses, objects, grid, laser_frame=laser_frame)
    path = Path(out)
    size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) if path.is_dir() else path.stat().st_size
    return ExportResult(
        out=path,
        storage=bag_storage(out),
        scans=len(scans),
        objects=run.objects,
        tracks=run.tracks,
        messages=counts,
        map_shape=None if grid is None else (int(grid.classes.shape[0]), int(grid.classes.shape[1])),
        bytes=int(size),
    )


def write_run_bag(
    out: str | Path,
    scans: Sequence[Scan],
    poses: Sequence[np.ndarray],
    objects: Sequence[DynamicObject],
    grid: Any = None,
    *,
    laser_frame: str = "laser",
    map_frame: str = "map",
) -> dict[str, int]:
    """Write the bag ``out`` (storage by its name, :func:`bag_storage`) of ``scans`` at laser
    ``poses`` (map frame), the detector's ``objects`` (placed at their scans by
    ``scan_index``) and the map ``grid`` (an OccupancyGrid or :class:`~dynslam.io.mapfiles.MapArrays`;
    None: no ``/map``). Returns the messages written per topic.

    Raises :class:`DynslamError` naming the scan when a pose is not three finite numbers, a
    scan's beams are not evenly spaced (a LaserScan has one angle step) or its stamp is before
    1970 (a bag's clock starts there), and naming ``out`` when it cannot be written; nothing is
    left at ``out`` then.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    if len(poses) != len(scans):
        raise DynslamError(f"{out}: {len(scans)} scans but {len(poses)} poses")
    storage = bag_storage(out)
    out = Path(out)
    store = get_typestore(Stores.ROS2_HUMBLE)
    messages = _Messages(store, map_frame, laser_frame)
    checked = [_checked_pose(p, s) for p, s in zip(poses, scans)]
    by_scan: dict[int, list[DynamicObject]] = {}
    for obj in objects:
        by_scan.setdefault(obj.scan_index, []).append(obj)
    # Stage in a fresh folder beside the output (same file system): the rename at the end is
    # what makes the bag appear, complete, or not at all.
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    # Named as the output, so that the names the bag holds (metadata's file paths) are its own.
    bag_dir = staging / (out.name if storage == "sqlite3-folder" else out.stem)
    counts = {t: 0 for t in (SCAN_TOPIC, TF_TOPIC, MAP_TOPIC, DETECTIONS_TOPIC, TRACKS_TOPIC)}
    try:
        writer = Writer(
            bag_dir, version=Writer.VERSION_LATEST,
            storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3,
        )
        writer.open()
        try:
            connections = {
                SCAN_TOPIC: writer.add_connection(SCAN_TOPIC, _LASER_SCAN, typestore=store),
                TF_TOPIC: writer.add_connection(TF_TOPIC, _TF_MESSAGE, typestore=store),
                DETECTIONS_TOPIC: writer.add_connection(DETECTIONS_TOPIC, _MARKER_ARRAY, typestore=store),
                TRACKS_TOPIC: writer.add_connection(TRACKS_TOPIC, _MARKER_ARRAY, typestore=store),
            }
            if grid is not None:
                connections[MAP_TOPIC] = writer.add_connection(
                    MAP_TOPIC, _OCCUPANCY_GRID, typestore=store, offered_qos_profiles=[_latched_qos()]
                )

            def put(topic: str, stamp_ns: int, message: Any) -> None:
                writer.write(connections[topic], stamp_ns, store.serialize_cdr(message, message.__msgtype__))
                counts[topic] += 1

            trails: dict[int, list[tuple[float, float, float]]] = {}
            for k, (scan, pose) in enumerate(zip(scans, checked)):
                stamp_ns = _stamp_ns(scan)
                if k == 0 and grid is not None:
                    # At the start: a viewer shows the latest map message at the playhead.
                    put(MAP_TOPIC, stamp_ns, messages.occupancy_grid(grid, stamp_ns))
                put(TF_TOPIC, stamp_ns, messages.tf(pose, stamp_ns))
                after = scans[k + 1].stamp - scan.stamp if k + 1 < len(scans) else 0.0
                put(SCAN_TOPIC, stamp_ns, messages.laser_scan(scan, stamp_ns, after))
                found = by_scan.get(scan.index, [])
                put(DETECTIONS_TOPIC, stamp_ns, messages.detections(found, stamp_ns))
                put(TRACKS_TOPIC, stamp_ns, messages.tracks(found, trails, scan.stamp, stamp_ns))
        except BaseException:
            if writer.storage is not None:
                writer.abort()
            raise
        writer.close()
        final = bag_dir if storage == "sqlite3-folder" else bag_dir / f"{out.stem}.{'mcap' if storage == 'mcap' else 'db3'}"
        if final.is_file():
            with final.open("rb+") as stream:
                os.fsync(stream.fileno())
            os.replace(final, out)
        else:
            os.rename(final, out)  # a folder: refused by check_bag_output when it exists
    except OSError as error:
        raise DynslamError(f"{out}: cannot write: {error.strerror or error}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    if grid is None:
        del counts[MAP_TOPIC]
    return counts


_LASER_SCAN = "sensor_msgs/msg/LaserScan"
_TF_MESSAGE = "tf2_msgs/msg/TFMessage"
_OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
_MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"


def _latched_qos() -> Any:
    """What map_server offers on /map: reliable, transient local, the last message."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
        zero, zero, QosLiveliness.AUTOMATIC, zero, False,
    )


def _checked_pose(raw: object, scan: Scan) -> np.ndarray:
    pose = np.asarray(raw, dtype=np.float64).reshape(-1)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise DynslamError(f"{scan.origin or f'scan {scan.index}'}: pose is not 3 finite numbers: {raw!r}")
    return pose


def _stamp_ns(scan: Scan) -> int:
    if not (math.isfinite(scan.stamp) and scan.stamp >= 0):
        raise DynslamError(
            f"{scan.origin or f'scan {scan.index}'}: stamp {scan.stamp!r} is before 1970, where a "
            "bag's clock starts"
        )
    return int(round(scan.stamp * 1e9))


def _yaw_quaternion(store: Any, yaw: float) -> Any:
    return store.types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)
    )


def _colour(track: int | None) -> tuple[float, float, float]:
    return _UNTRACKED if track is None else _PALETTE[track % len(_PALETTE)]


class _Messages:
    """The ROS 2 messages of a run, as ``rosbags`` message objects of ``store``."""

    def __init__(self, store: Any, map_frame: str, laser_frame: str) -> None:
        self.store = store
        self.types = store.types
        self.map_frame = map_frame
        self.laser_frame = laser_frame

    def header(self, stamp_ns: int, frame: str) -> Any:
        sec, nanosec = divmod(stamp_ns, 10**9)
        return self.types["std_msgs/msg/Header"](
            stamp=self.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame
        )

    def point(self, x: float, y: float, z: float = 0.0) -> Any:
        return self.types["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z))

    def pose(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> Any:
        return self.types["geometry_msgs/msg/Pose"](
            position=self.point(x, y), orientation=_yaw_quaternion(self.store, yaw)
        )

    def tf(self, pose: np.ndarray, stamp_ns: int) -> Any:
        t = self.types
        transform = t["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp_ns, self.map_frame),
            child_frame_id=self.laser_frame,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=float(pose[0]), y=float(pose[1]), z=0.0),
                rotation=_yaw_quaternion(self.store, float(pose[2])),
            ),
        )
        return t[_TF_MESSAGE](transforms=[transform])

    def laser_scan(self, scan: Scan, stamp_ns: int, scan_time: float) -> Any:
        angles = scan.angles
        step = float((angles[-1] - angles[0]) / (len(angles) - 1)) if len(angles) > 1 else 0.0
        if len(angles) > 2 and float(np.max(np.abs(np.diff(angles) - step))) > _ANGLE_TOLERANCE:
            raise DynslamError(
                f"{scan.origin or f'scan {scan.index}'}: beams are not evenly spaced, which a "
                "LaserScan (one angle_increment) cannot hold"
            )
        # REP 117: +inf is "no return"; a NaN (an unreadable beam) is written as one too.
        ranges = np.where(np.isnan(scan.ranges), np.inf, scan.ranges).astype(np.float32)
        return self.types[_LASER_SCAN](
            header=self.header(stamp_ns, self.laser_frame),
            angle_min=float(angles[0]) if len(angles) else 0.0,
            angle_max=float(angles[-1]) if len(angles) else 0.0,
            angle_increment=step,
            time_increment=0.0,
            scan_time=float(max(scan_time, 0.0)),
            range_min=float(scan.range_min),
            range_max=float(scan.range_max),
            ranges=ranges,
            intensities=np.zeros(0, dtype=np.float32),
        )

    def occupancy_grid(self, grid: Any, stamp_ns: int) -> Any:
        from dynslam.io.mapfiles import map_arrays

        m = map_arrays(grid)
        height, width = m.classes.shape
        header = self.header(stamp_ns, self.map_frame)
        info = self.types["nav_msgs/msg/MapMetaData"](
            map_load_time=header.stamp,
            resolution=float(m.resolution),
            width=int(width),
            height=int(height),
            origin=self.pose(*m.origin),
        )
        # Both row-major from the cell at the origin, rows going up: the classes as they are.
        data = np.ascontiguousarray(m.classes, dtype=np.int8).reshape(-1)
        return self.types[_OCCUPANCY_GRID](header=header, info=info, data=data)

    def marker(
        self, stamp_ns: int, ns: str, ident: int, kind: int, *, points: Sequence[tuple[float, float, float]] = (),
        colour: tuple[float, float, float] = _UNTRACKED, scale: tuple[float, float, float] = (0.03, 0.0, 0.0),
        text: str = "", at: tuple[float, float, float] = (0.0, 0.0, 0.0), action: int = 0,
    ) -> Any:
        t = self.types
        pose = t["geometry_msgs/msg/Pose"](
            position=self.point(*at), orientation=_yaw_quaternion(self.store, 0.0)
        )
        return t["visualization_msgs/msg/Marker"](
            header=self.header(stamp_ns, self.map_frame),
            ns=ns,
            id=ident,
            type=kind,
            action=action,
            pose=pose,
            scale=t["geometry_msgs/msg/Vector3"](x=scale[0], y=scale[1], z=scale[2]),
            color=t["std_msgs/msg/ColorRGBA"](r=colour[0], g=colour[1], b=colour[2], a=1.0),
            lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=False,
            points=[self.point(*p) for p in points],
            colors=[],
            texture_resource="",
            texture=t["sensor_msgs/msg/CompressedImage"](
                header=self.header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)
            ),
            uv_coordinates=[],
            text=text,
            mesh_resource="",
            mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)),
            mesh_use_embedded_materials=False,
        )

    def _array(self, stamp_ns: int, markers: list[Any]) -> Any:
        # DELETEALL first (empty namespace: all of the topic's): the scan before's markers go.
        clear = self.marker(stamp_ns, "", 0, 0, action=3)
        return self.types[_MARKER_ARRAY](markers=[clear, *markers])

    def detections(self, objects: Sequence[DynamicObject], stamp_ns: int) -> Any:
        markers = []
        for k, obj in enumerate(objects):
            x0, y0, x1, y1 = (float(v) for v in obj.bbox)
            colour = _colour(obj.track)
            outline = [(x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0), (x0, y1, 0.0), (x0, y0, 0.0)]
            markers.append(self.marker(stamp_ns, "boxes", k, 4, points=outline, colour=colour))
            if obj.track is not None:
                label = f"{obj.track}" if obj.confirmed else f"{obj.track}?"
                markers.append(
                    self.marker(stamp_ns, "ids", k, 9, text=label, colour=colour, scale=(0.0, 0.0, 0.25),
                                at=(x1, y1, 0.2))
                )
        return self._array(stamp_ns, markers)

    def tracks(
        self,
        objects: Sequence[DynamicObject],
        trails: dict[int, list[tuple[float, float, float]]],
        stamp: float,
        stamp_ns: int,
    ) -> Any:
        """The confirmed tracks among ``objects``; ``trails`` (track -> (stamp, x, y)) grows
        with them and forgets what is older than :data:`TRAIL_SECONDS`."""
        markers = []
        seen: set[int] = set()
        for obj in objects:
            if obj.track is None or not obj.confirmed or obj.track in seen:
                continue
            seen.add(obj.track)
            x, y = (float(v) for v in obj.center)
            trail = [p for p in trails.get(obj.track, []) if stamp - p[0] <= TRAIL_SECONDS]
            trail.append((stamp, x, y))
            trails[obj.track] = trail
            colour = _colour(obj.track)
            k = obj.track
            if len(trail) > 1:
                path = [(px, py, 0.0) for _t, px, py in trail]
                markers.append(self.marker(stamp_ns, "trails", k, 4, points=path, colour=colour, scale=(0.04, 0, 0)))
            speed = ""
            if obj.velocity is not None:
                vx, vy = (float(v) for v in obj.velocity)
                if math.isfinite(vx) and math.isfinite(vy):
                    # Shaft 5 cm, head 10 cm wide and long; the tip is where it is in 1 s.
                    markers.append(
                        self.marker(stamp_ns, "velocities", k, 0, points=[(x, y, 0.0), (x + vx, y + vy, 0.0)],
                                    colour=colour, scale=(0.05, 0.1, 0.1))
                    )
                    speed = f" {math.hypot(vx, vy):.2f} m/s"
            markers.append(
                self.marker(stamp_ns, "labels", k, 9, text=f"track {obj.track}{speed}", colour=colour,
                            scale=(0.0, 0.0, 0.25), at=(x, y, 0.5))
            )
        return self._array(stamp_ns, markers)
