"""One laser scan and the pose it was taken from: the unit every reader yields."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dynslam import _core

__all__ = ["Scan"]


@dataclass(eq=False)
class Scan:
    """A 2D laser scan as recorded, with its laser pose.

    ``ranges`` keeps every beam as the log has it, invalid returns included, so that beam indices
    stay those of the recording; :attr:`valid` says which beams are real returns, and all geometry
    (:meth:`points_local`, :meth:`points_global`) uses only those.
    """

    #: Range of each beam in metres, as recorded (float64, shape (n,)).
    ranges: np.ndarray
    #: Angle of each beam in the laser frame, radians (float64, shape (n,)).
    angles: np.ndarray
    #: Time of the scan in seconds, as the log gives it.
    stamp: float
    #: Returns at or below this range are invalid (metres).
    range_min: float = 0.0
    #: Returns at or above this range mean "no return" (metres).
    range_max: float = float("inf")
    #: Laser pose [x, y, theta] in the log's global frame, or None when the log has none.
    pose: np.ndarray | None = None
    #: Robot odometry [x, y, theta] as logged, or None.
    odometry: np.ndarray | None = None
    #: 0-based index of this scan among the log's laser scans.
    index: int = 0
    #: Where the scan came from, for messages: ``path:line`` or ``path@message``.
    origin: str = ""
    _valid: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.ranges = np.ascontiguousarray(self.ranges, dtype=np.float64)
        self.angles = np.ascontiguousarray(self.angles, dtype=np.float64)
        if self.ranges.ndim != 1 or self.ranges.shape != self.angles.shape:
            raise _core.DynslamError(
                f"{self.origin or 'scan'}: ranges {self.ranges.shape} and angles "
                f"{self.angles.shape} must be 1-D of equal length"
            )
        if self.pose is not None:
            self.pose = np.asarray(self.pose, dtype=np.float64).reshape(3)
        if self.odometry is not None:
            self.odometry = np.asarray(self.odometry, dtype=np.float64).reshape(3)

    @classmethod
    def from_start_step(
        cls, ranges: np.ndarray, start_angle: float, angle_step: float, **kwargs: object
    ) -> Scan:
        """A scan whose beam i points at ``start_angle + i * angle_step``."""
        ranges = np.asarray(ranges, dtype=np.float64)
        angles = start_angle + angle_step * np.arange(ranges.size, dtype=np.float64)
        return cls(ranges=ranges, angles=angles, **kwargs)  # type: ignore[arg-type]

    @classmethod
    def from_laserscan(
        cls,
        msg: object,
        pose: np.ndarray | None = None,
        *,
        odometry: np.ndarray | None = None,
        stamp: float | None = None,
        origin: str = "",
    ) -> Scan:
        """A scan from anything shaped like a ``sensor_msgs/LaserScan`` message: an rclpy or
        rospy message, a ``rosbags`` one, or a plain object with the same fields.

        Read are ``ranges``, ``angle_min``, ``angle_increment``, ``range_min``, ``range_max``
        and ``header.stamp`` (``sec`` + ``nanosec`` as in ROS 2, ``secs`` + ``nsecs`` as in
        ROS 1, or a number of seconds); ``stamp`` (seconds) replaces the header's. Beam i
        points at ``angle_min + i * angle_increment``. ``pose`` is the laser's pose
        ``[x, y, theta]`` (None: unknown, as :class:`~dynslam.perception.slam.Slam` takes it), and
        ``odometry`` the robot's. A missing field raises :class:`DynslamError` naming it.
        """
        what = type(msg).__name__

        def field_of(obj: object, name: str, path: str) -> object:
            try:
                return getattr(obj, name)
            except AttributeError:
                raise _core.DynslamError(
                    f"{what} has no {path} (expected a sensor_msgs/LaserScan)"
                ) from None

        def number(name: str) -> float:
            value = field_of(msg, name, name)
            try:
                return float(value)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise _core.DynslamError(f"{what}.{name}: not a number: {value!r}") from None

        ranges = np.asarray(field_of(msg, "ranges", "ranges"), dtype=np.float64).reshape(-1)
        if stamp is None:
            stamp = _stamp_seconds(field_of(field_of(msg, "header", "header"), "stamp", "header.stamp"), what)
        return cls.from_start_step(
            ranges,
            number("angle_min"),
            number("angle_increment"),
            stamp=float(stamp),
            range_min=number("range_min"),
            range_max=number("range_max"),
            pose=pose,
            odometry=odometry,
            origin=origin,
        )

    def __len__(self) -> int:
        return int(self.ranges.size)

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of real returns: finite, > 0, > range_min and < range_max."""
        if self._valid is None:
            r = self.ranges
            with np.errstate(invalid="ignore"):
                self._valid = (
                    np.isfinite(r) & (r > 0.0) & (r > self.range_min) & (r < self.range_max)
                )
        return self._valid

    @property
    def invalid_count(self) -> int:
        """How many beams are not real returns."""
        return int(self.ranges.size - np.count_nonzero(self.valid))

    def points_local(self) -> np.ndarray:
        """The valid returns as (m, 2) points in the laser frame."""
        return self.points_global(np.zeros(3))

    def points_global(self, pose: np.ndarray | None = None) -> np.ndarray:
        """The valid returns as (m, 2) points in the global frame (Eq. 1 of the paper).

        Uses ``pose`` if given, else the scan's own pose; raises if neither exists.
        """
        use = self.pose if pose is None else np.asarray(pose, dtype=np.float64)
        if use is None:
            raise _core.DynslamError(f"{self.origin or 'scan'}: scan has no pose")
        points, _beams, _invalid = _core.scan_to_points(
            self.ranges, self.angles, [float(v) for v in use], self.range_min, self.range_max
        )
        return points


def _stamp_seconds(stamp: object, what: str) -> float:
    """Seconds of a ROS 2 (``sec``/``nanosec``) or ROS 1 (``secs``/``nsecs``) time, or a number."""
    for whole, part in (("sec", "nanosec"), ("secs", "nsecs")):
        if hasattr(stamp, whole) and hasattr(stamp, part):
            return int(getattr(stamp, whole)) + int(getattr(stamp, part)) * 1e-9
    try:
        return float(stamp)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise _core.DynslamError(
            f"{what}.header.stamp: expected sec and nanosec (or secs and nsecs), got {stamp!r}"
        ) from None
