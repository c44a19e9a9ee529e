"""Visualisers of the closed loop: they only read :mod:`dynslam.records`.

A :class:`Visualizer` is handed the title once (:meth:`~Visualizer.begin`), every
:class:`~dynslam.records.CycleRecord` (:meth:`~Visualizer.log_cycle`), the
:class:`~dynslam.records.RunRecord` at the end (:meth:`~Visualizer.finish`) and is then closed.
:class:`NullVisualizer` does nothing; :class:`RerunVisualizer` writes a rerun recording (an
``.rrd`` file and/or a spawned viewer).

Entity paths of the rerun recording (timelines ``time`` in seconds and ``cycle``)::

    world                 Transform3D flipping y (rerun's 2D views draw y down; the map is y up)
    world/map             occupancy grid, Image (grey unknown, white free, black occupied) under
                          a Transform3D that scales pixels to metres and moves them to the origin
    world/objects         Boxes2D, labels "id N", coloured by track
    world/velocities      Arrows2D from each tracked object's centre: its velocity, one second
    world/predictions     LineStrips2D, one strip per confirmed track
    world/path            LineStrips2D, the path being followed
    world/replans         LineStrips2D, earlier paths, faint
    world/robot           Transform3D: the estimated (laser) pose, a frame the viewer can follow
    world/robot/body      LineStrips2D, footprint circle and heading line, in the robot frame
    world/robot/scan/static   Points2D, grey, in the robot frame
    world/robot/scan/dynamic  Points2D, red, in the robot frame
    world/robot_truth     LineStrips2D, the same at the true pose (when a simulator knows it)
    world/people_truth    Points2D with radii (true movers)
    world/goal            Points2D
    world/trajectory      LineStrips2D, logged by finish(): estimated (and true) trajectory
    events                TextLog: re-plans, stops, evasive moves, the final metrics
    metrics/cycle_ms      Scalars
    metrics/speed         Scalars, commanded speed in m/s
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from collections import deque
from pathlib import Path
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from dynslam.errors import DynslamError
from dynslam.geometry import to_body
from dynslam.records import CycleRecord, GridSnapshot, RunRecord

__all__ = ["NullVisualizer", "RerunVisualizer", "Visualizer", "grid_to_grey", "track_color"]

Bounds = tuple[float, float, float, float]


@runtime_checkable
class Visualizer(Protocol):
    """What the closed loop calls; every method must be cheap and must not raise on bad data."""

    def begin(self, title: str, world_bounds: Bounds | None) -> None:
        """Start a run; ``world_bounds`` is (x_min, y_min, x_max, y_max) in metres, if known."""

    def log_cycle(self, c: CycleRecord) -> None:
        """Show one cycle."""

    def finish(self, run: RunRecord) -> None:
        """Show what the whole run left (final map, trajectories, metrics)."""

    def close(self) -> None:
        """Flush and release everything; safe to call twice."""


class NullVisualizer:
    """A visualiser that does nothing (``--no-viz``)."""

    def begin(self, title: str, world_bounds: Bounds | None) -> None:
        pass

    def log_cycle(self, c: CycleRecord) -> None:
        pass

    def finish(self, run: RunRecord) -> None:
        pass

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------------------------
# Colours

#: Distinct colours for track ids (tab10-like), RGB.
_PALETTE = np.array(
    [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (188, 189, 34),
        (23, 190, 207),
        (127, 127, 127),
    ],
    dtype=np.uint8,
)
_UNTRACKED = (160, 160, 160)


#: What to say when the ``viz`` extra is missing (``what``: what it would have made).
VIZ_HINT = "{what} needs the viz extra (rerun-sdk, matplotlib): pip install 'dynslam[viz]'"


def _packed(*rgba: int) -> np.ndarray:
    """A colour as rerun's packed 0xRRGGBBAA (half the logging cost of an RGB tuple)."""
    r, g, b = rgba[:3]
    a = rgba[3] if len(rgba) > 3 else 255
    return np.array([(r << 24) | (g << 16) | (b << 8) | a], dtype=np.uint32)


_STATIC = _packed(130, 130, 130)
_DYNAMIC = _packed(230, 30, 30)
_PATH = _packed(20, 110, 230)
_REPLAN = _packed(20, 110, 230, 60)
_ROBOT = _packed(0, 90, 200)
_ROBOT_TRUTH = _packed(0, 170, 60)
_PEOPLE = _packed(255, 150, 0, 160)
_GOAL = _packed(0, 200, 0)
_BOUNDS = _packed(90, 90, 90)
_PACKED_PALETTE = (
    (_PALETTE[:, 0].astype(np.uint32) << 24)
    | (_PALETTE[:, 1].astype(np.uint32) << 16)
    | (_PALETTE[:, 2].astype(np.uint32) << 8)
    | np.uint32(255)
)
_PACKED_UNTRACKED = _packed(*_UNTRACKED)[0]


def _track_colors(tracks: Sequence[int | None]) -> np.ndarray:
    out = np.empty(len(tracks), dtype=np.uint32)
    for i, t in enumerate(tracks):
        out[i] = _PACKED_UNTRACKED if t is None or t < 0 else _PACKED_PALETTE[t % len(_PALETTE)]
    return out

#: Grey levels of the map: unknown, free, occupied.
_GREY_UNKNOWN = 160
_GREY_FREE = 255
_GREY_OCCUPIED = 0


def track_color(track: int | None) -> tuple[int, int, int]:
    """The colour of a track id (grey for None or negative)."""
    if track is None or track < 0:
        return _UNTRACKED
    r, g, b = _PALETTE[track % len(_PALETTE)]
    return int(r), int(g), int(b)


def grid_to_grey(cells: np.ndarray) -> np.ndarray:
    """ROS occupancy (-1 unknown, 0..100) to uint8 grey: unknown grey, free white, occupied black.

    Values between 0 and 100 shade linearly from white to black. Row order is kept.
    """
    c = np.asarray(cells)
    if c.dtype == np.int8 or c.dtype == np.int16 or c.dtype == np.int32 or c.dtype == np.int64:
        v = c.astype(np.int16, copy=False)
    else:
        v = np.rint(c).astype(np.int16)
    lut = np.empty(256, dtype=np.uint8)
    lut[:] = _GREY_UNKNOWN  # anything outside 0..100 counts as unknown
    lut[0:101] = np.rint(255.0 - np.arange(101) * 2.55).astype(np.uint8)
    lut[0] = _GREY_FREE
    lut[100] = _GREY_OCCUPIED
    return lut[np.clip(v, -1, 255).astype(np.uint8)]  # -1 wraps to 255 -> unknown


_UNIT_CIRCLE = np.column_stack(
    (np.cos(np.linspace(0.0, 2.0 * math.pi, 25)), np.sin(np.linspace(0.0, 2.0 * math.pi, 25)))
).astype(np.float32)


def _circle(x: float, y: float, r: float) -> np.ndarray:
    return _UNIT_CIRCLE * np.float32(r) + np.array([x, y], dtype=np.float32)


def _footprint(pose: tuple[float, float, float], radius: float) -> list[np.ndarray]:
    x, y, th = (float(v) for v in pose[:3])
    r = max(float(radius), 1e-3)
    heading = np.array(
        [[x, y], [x + r * 1.6 * math.cos(th), y + r * 1.6 * math.sin(th)]], dtype=np.float32
    )
    return [_circle(x, y, r), heading]


def _as_points(a: np.ndarray | None) -> np.ndarray:
    if a is None:
        return np.zeros((0, 2), dtype=np.float32)
    p = np.asarray(a, dtype=np.float32)
    if p.ndim != 2 or p.shape[0] == 0:
        return np.zeros((0, 2), dtype=np.float32)
    return p[:, :2]


# --------------------------------------------------------------------------------------------
# Rerun


class RerunVisualizer:
    """Logs the closed loop to rerun: an ``.rrd`` file (``path``) and/or a spawned viewer.

    Uses its own :class:`rerun.RecordingStream`, never the global one, so several can live in
    one process (tests). ``grid_every``: log only every n-th grid snapshot (grids are the
    heaviest entity; the pipeline already sends one only when it rebuilt the map).

    ``flip_y``: rerun's 2D views draw y downwards; with ``flip_y`` the ``world`` entity gets a
    ``Transform3D`` with scale (1, -1, 1) so that maps, scans and paths appear y-up as usual.
    Coordinates of every entity under ``world`` stay in world metres.
    """

    def __init__(
        self,
        path: str | Path | None = None,
        spawn: bool = False,
        app_id: str = "dynslam",
        grid_every: int = 1,
        *,
        flip_y: bool = True,
        max_replans: int = 30,
    ) -> None:
        try:
            import rerun as rr
        except ImportError:
            raise DynslamError(VIZ_HINT.format(what="a rerun recording")) from None

        self._rr = rr
        self.path = Path(path) if path is not None else None
        self.grid_every = max(1, int(grid_every))
        self.flip_y = flip_y
        self.spawned = False
        self._rec = rr.RecordingStream(app_id)
        self._closed = False
        self._errors = 0
        self._grid_count = 0
        self._last_path: np.ndarray | None = None
        self._old_paths: deque[np.ndarray] = deque(maxlen=max(1, max_replans))
        self._had_objects = self._had_pred = self._had_people = self._had_path = self._had_arrows = False
        self._had_goal = False
        self._goal: tuple[float, float] | None = None
        self._was_stopped = False
        self._was_evasive = False
        self._last_stamp = 0.0
        self._last_index = 0
        self._title = app_id
        self._bounds: Bounds | None = None

        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.path)))
        if spawn:
            if self._spawn_viewer():
                sinks.append(rr.GrpcSink())
        if not sinks:
            if spawn:
                warnings.warn(
                    "rerun viewer could not be started and no .rrd path was given: "
                    "nothing will be recorded",
                    RuntimeWarning,
                    stacklevel=2,
                )
            self._rec = rr.RecordingStream(app_id, default_enabled=False)
        else:
            self._rec.set_sinks(*sinks)

    # -- setup -----------------------------------------------------------------------------

    def _spawn_viewer(self) -> bool:
        """Start a viewer process (not connecting); False, with a warning, when impossible."""
        if sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        ):
            warnings.warn(
                "no display (DISPLAY/WAYLAND_DISPLAY unset): not spawning the rerun viewer"
                + (f"; recording to {self.path} only" if self.path else ""),
                RuntimeWarning,
                stacklevel=3,
            )
            return False
        try:
            self._rec.spawn(connect=False)
        except Exception as e:  # noqa: BLE001 - the viewer is optional
            warnings.warn(
                f"could not spawn the rerun viewer ({e})"
                + (f"; recording to {self.path} only" if self.path else ""),
                RuntimeWarning,
                stacklevel=3,
            )
            return False
        self.spawned = True
        return True

    def _blueprint(self):
        import rerun.blueprint as rrb

        bounds = None
        if self._bounds is not None:
            x0, y0, x1, y1 = self._bounds
            if self.flip_y:
                y0, y1 = -y1, -y0
            bounds = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[y0, y1])
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    name="world", origin="/", contents=["+ /world/**"], visual_bounds=bounds
                ),
                rrb.Vertical(
                    rrb.TimeSeriesView(name="metrics", origin="/metrics"),
                    rrb.TextLogView(name="events", origin="/events"),
                    row_shares=[2, 1],
                ),
                column_shares=[3, 1],
            ),
            collapse_panels=False,
        )

    def begin(self, title: str, world_bounds: Bounds | None) -> None:
        rr = self._rr
        self._title = title or self._title
        if world_bounds is not None:
            x0, y0, x1, y1 = (float(v) for v in world_bounds)
            self._bounds = (x0, y0, x1, y1)
        else:
            self._bounds = None
        rec = self._rec
        try:
            rec.send_recording_name(self._title)
        except Exception:  # noqa: BLE001 - cosmetic
            pass
        try:
            rec.send_blueprint(self._blueprint())
        except Exception as e:  # noqa: BLE001 - the blueprint is a nicety
            warnings.warn(f"rerun blueprint not sent: {e}", RuntimeWarning, stacklevel=2)
        scale = [1.0, -1.0, 1.0] if self.flip_y else [1.0, 1.0, 1.0]
        rec.log("world", rr.Transform3D(scale=scale), static=True)
        if self._bounds is not None:
            x0, y0, x1, y1 = self._bounds
            rec.log(
                "world/bounds",
                rr.LineStrips2D(
                    [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]],
                    colors=_BOUNDS,
                    radii=[-1.0],
                ),
                static=True,
            )
        rec.log("events", rr.TextLog(f"start: {self._title}", level="INFO"))

    # -- per cycle -------------------------------------------------------------------------

    def _log_grid(self, g: GridSnapshot) -> None:
        rr = self._rr
        grey = np.ascontiguousarray(grid_to_grey(g.cells))
        res = float(g.resolution)
        ox, oy = float(g.origin[0]), float(g.origin[1])
        # Pixel (col, row) spans [col, col+1] x [row, row+1] in image space; scaling by the
        # resolution and moving by the origin makes it the cell's square in world metres. Row 0
        # of the grid is the bottom (y = origin y), and image row 0 is at image y = 0, so the
        # rows are kept as they are: y grows with the row in both (the y-up look comes from
        # the flip on `world`).
        self._rec.log(
            "world/map",
            rr.Transform3D(translation=[ox, oy, 0.0], scale=[res, res, 1.0]),
            rr.Image(grey, color_model="L", draw_order=-10.0),
        )

    def log_cycle(self, c: CycleRecord) -> None:
        if self._closed:
            return
        try:
            self._log_cycle(c)
        except Exception as e:  # noqa: BLE001 - a visualiser must never stop the robot
            self._errors += 1
            if self._errors == 1:
                warnings.warn(
                    f"rerun logging failed in cycle {c.index}: {e!r} (further errors are silent)",
                    RuntimeWarning,
                    stacklevel=2,
                )

    def _log_cycle(self, c: CycleRecord) -> None:
        rr = self._rr
        rec = self._rec
        rec.set_time("cycle", sequence=int(c.index))
        rec.set_time("time", duration=float(c.stamp))
        self._last_stamp, self._last_index = float(c.stamp), int(c.index)

        if c.grid is not None:
            if self._grid_count % self.grid_every == 0:
                self._log_grid(c.grid)
            self._grid_count += 1

        # The robot is a frame: its scan and body hang under it, so the viewer can follow it.
        x, y, theta = (float(v) for v in c.pose[:3])
        rec.log(
            "world/robot",
            rr.Transform3D(translation=[x, y, 0.0], rotation=rr.RotationAxisAngle(axis=[0.0, 0.0, 1.0], radians=theta)),
        )
        pts = to_body(c.pose, _as_points(c.points)).astype(np.float32).reshape(-1, 2)
        dyn = np.asarray(c.dynamic, dtype=bool).reshape(-1)
        if dyn.shape[0] != pts.shape[0]:
            dyn = np.zeros(pts.shape[0], dtype=bool)
        rec.log("world/robot/scan/static", rr.Points2D(pts[~dyn], colors=_STATIC, radii=-1.5))
        rec.log("world/robot/scan/dynamic", rr.Points2D(pts[dyn], colors=_DYNAMIC, radii=-2.5))

        if c.objects or self._had_objects:
            if c.objects:
                bb = np.array([o.bbox for o in c.objects], dtype=np.float32).reshape(-1, 4)
                labels = ["new" if o.track is None else f"id {o.track}" for o in c.objects]
                colors = _track_colors([o.track for o in c.objects])
                rec.log(
                    "world/objects",
                    rr.Boxes2D(
                        mins=bb[:, :2], sizes=bb[:, 2:] - bb[:, :2], labels=labels, colors=colors
                    ),
                )
            else:
                rec.log("world/objects", rr.Clear(recursive=False))
            moving = [o for o in c.objects if o.velocity is not None]
            if moving:
                # Where each will be in a second at its track's velocity.
                rec.log(
                    "world/velocities",
                    rr.Arrows2D(
                        origins=np.array([o.center for o in moving], dtype=np.float32),
                        vectors=np.array([o.velocity for o in moving], dtype=np.float32),
                        colors=_track_colors([o.track for o in moving]),
                        radii=-1.5,
                    ),
                )
            elif self._had_arrows:
                rec.log("world/velocities", rr.Clear(recursive=False))
            self._had_arrows = bool(moving)
            self._had_objects = bool(c.objects)

        if c.predictions or self._had_pred:
            if c.predictions:
                strips, tids = [], []
                for tid, fut in c.predictions:
                    p = _as_points(fut)
                    if p.shape[0] == 0:
                        continue
                    strips.append(p)
                    tids.append(int(tid))
                rec.log(
                    "world/predictions",
                    rr.LineStrips2D(
                        strips,
                        colors=_track_colors(tids),
                        labels=[f"id {t}" for t in tids],
                        show_labels=False,
                        radii=-1.5,
                    ),
                )
            else:
                rec.log("world/predictions", rr.Clear(recursive=False))
            self._had_pred = bool(c.predictions)

        self._log_path(c)

        rec.log(
            "world/robot/body",
            rr.LineStrips2D(_footprint((0.0, 0.0, 0.0), c.robot_radius), colors=_ROBOT, radii=-2.0),
        )
        if c.true_pose is not None:
            rec.log(
                "world/robot_truth",
                rr.LineStrips2D(
                    _footprint(c.true_pose, c.robot_radius), colors=_ROBOT_TRUTH, radii=-1.0
                ),
            )

        if c.movers or self._had_people:
            if c.movers:
                m = np.array([mv[:4] for mv in c.movers], dtype=np.float32).reshape(-1, 4)
                rec.log(
                    "world/people_truth",
                    rr.Points2D(
                        m[:, 1:3],
                        radii=m[:, 3],
                        colors=_PEOPLE,
                        labels=[f"p{int(i)}" for i in m[:, 0]],
                        show_labels=False,
                    ),
                )
            else:
                rec.log("world/people_truth", rr.Clear(recursive=False))
            self._had_people = bool(c.movers)

        goal = None if c.goal is None else (float(c.goal[0]), float(c.goal[1]))
        if goal != self._goal:
            if goal is None:
                rec.log("world/goal", rr.Clear(recursive=False))
            else:
                rec.log(
                    "world/goal",
                    rr.Points2D([goal], colors=_GOAL, radii=0.15, labels=["goal"]),
                )
            self._goal = goal

        if c.stopped and not self._was_stopped:
            rec.log("events", rr.TextLog("stopped: object within 0.5 m", level="WARN"))
        self._was_stopped = bool(c.stopped)
        if c.evasive and not self._was_evasive:
            rec.log("events", rr.TextLog("evasive move: keeping clear of a mover", level="INFO"))
        self._was_evasive = bool(c.evasive)

        rec.log("metrics/cycle_ms", rr.Scalars(float(c.cycle_ms)))
        vx, vy = float(c.command[0]), float(c.command[1])
        rec.log("metrics/speed", rr.Scalars(math.hypot(vx, vy)))

    def _log_path(self, c: CycleRecord) -> None:
        rr = self._rr
        rec = self._rec
        if c.replan is not None:
            rec.log("events", rr.TextLog(f"re-plan: {c.replan}", level="INFO"))
            if self._last_path is not None and self._last_path.shape[0] >= 2:
                self._old_paths.append(self._last_path)
                rec.log(
                    "world/replans",
                    rr.LineStrips2D(list(self._old_paths), colors=_REPLAN, radii=-1.0),
                )
        if c.path is None:
            if self._had_path:
                rec.log("world/path", rr.Clear(recursive=False))
            self._had_path = False
            self._last_path = None
            return
        p = _as_points(c.path)
        rec.log("world/path", rr.LineStrips2D([p], colors=_PATH, radii=-2.0))
        self._had_path = True
        self._last_path = p

    # -- end -------------------------------------------------------------------------------

    def finish(self, run: RunRecord) -> None:
        if self._closed:
            return
        rr = self._rr
        rec = self._rec
        rec.set_time("cycle", sequence=self._last_index)
        rec.set_time("time", duration=self._last_stamp)
        if run.grid is not None:
            self._log_grid(run.grid)
        strips, colors = [], []
        traj = _as_points(run.trajectory)
        if traj.shape[0] >= 2:
            strips.append(traj)
            colors.append(_ROBOT)
        if run.true_trajectory is not None:
            tt = _as_points(run.true_trajectory)
            if tt.shape[0] >= 2:
                strips.append(tt)
                colors.append(_ROBOT_TRUTH)
        if strips:
            rec.log(
                "world/trajectory",
                rr.LineStrips2D(strips, colors=np.concatenate(colors), radii=-1.5),
            )
        if run.metrics:
            text = ", ".join(f"{k}={_fmt(v)}" for k, v in run.metrics.items())
            rec.log("events", rr.TextLog(f"finished: {text}", level="INFO"))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._rec.flush()
        finally:
            try:
                self._rec.disconnect()
            except Exception:  # noqa: BLE001
                pass

    def __enter__(self) -> RerunVisualizer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)
