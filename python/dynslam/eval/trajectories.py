"""Trajectory files for other tools: TUM and KITTI as ``evo`` reads them, and the base's poses.

dynslam's own poses file (:func:`dynslam.eval.slam.write_poses`) holds ``stamp x y theta`` of the
*laser*. Tools such as ``evo_traj`` and ``evo_ape`` (https://github.com/MichaelGrupp/evo) read
3D trajectories instead; :func:`write_trajectory` writes the planar poses as:

``poses``
    dynslam's file: a ``# stamp x y theta`` header, then ``stamp x y theta`` lines.
``tum``
    The TUM RGB-D format (``evo_traj tum FILE``): a ``# stamp x y z qx qy qz qw`` header, then
    one line a pose, ``z = 0`` and the unit quaternion of the yaw about +z
    (``qx = qy = 0``, ``qz = sin(theta / 2)``, ``qw = cos(theta / 2)``).
``kitti``
    The KITTI odometry format (``evo_traj kitti FILE``): no header, no stamps, one line a pose
    holding the first three rows of its 4 x 4 matrix, row by row:
    ``r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz`` with ``R`` the rotation by theta about +z
    and ``t = (x, y, 0)``.

Numbers are written with ``repr``: :func:`read_trajectory` gives back the same floats.

The base's poses
----------------
A laser log gives the laser's poses; the robot's base sits at a fixed offset from the laser
(the mounting). Where the log gives both (a CARMEN ``ROBOTLASER1`` line holds ``laser_x ...`` and
``robot_x ...``; a bag's odometry gives the base and its tf the base→laser transform), each
scan's :attr:`~dynslam.io.datasets.Scan.pose` is the laser's pose and
:attr:`~dynslam.io.datasets.Scan.odometry` the base's, and the mounting is
``odometry⁻¹ ∘ pose`` (:func:`laser_offset`, which checks that it stays the same). The base's
pose is then ``laser ∘ mounting⁻¹`` (:func:`base_poses`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Literal

import numpy as np

from dynslam.errors import DynslamError, LogFormatError
from dynslam.eval.slam import check_trajectory
from dynslam.geometry import between, compose, wrap

__all__ = [
    "TRAJECTORY_FORMATS",
    "base_poses",
    "laser_offset",
    "read_trajectory",
    "write_trajectory",
]

TrajectoryFormat = Literal["poses", "tum", "kitti"]
#: The formats :func:`write_trajectory` writes.
TRAJECTORY_FORMATS: tuple[str, ...] = ("poses", "tum", "kitti")
#: How far the laser's mounting may vary between the scans of one log and still count as fixed
#: (metres and radians): CARMEN logs print poses to a few decimals.
OFFSET_TOLERANCE = (0.01, 0.01)


def laser_offset(scans: Iterable[object]) -> np.ndarray:
    """The laser's pose ``[x, y, theta]`` in the base's frame, from scans that carry both the
    laser's pose (``pose``) and the base's (``odometry``), as ROBOTLASER1 lines and bags with
    odometry and tf give them.

    Raises :class:`DynslamError` when no scan has both, or when the offset is not the same in
    every scan (within :data:`OFFSET_TOLERANCE`): then ``odometry`` is not the base's pose in
    the laser pose's frame (an FLASER log's raw odometry, say) and gives no offset.
    """
    offsets: list[np.ndarray] = []
    first_origin = ""
    for scan in scans:
        pose = getattr(scan, "pose", None)
        base = getattr(scan, "odometry", None)
        if pose is None or base is None:
            continue
        offset = between(base, pose)
        if offsets:
            ref = offsets[0]
            turn = abs(float(wrap(offset[2] - ref[2])))
            if float(np.hypot(*(offset[:2] - ref[:2]))) > OFFSET_TOLERANCE[0] or turn > OFFSET_TOLERANCE[1]:
                where = getattr(scan, "origin", "") or f"scan {getattr(scan, 'index', len(offsets))}"
                raise DynslamError(
                    f"{where}: the laser's offset from the robot is {_fmt(offset)} here but "
                    f"{_fmt(ref)} at {first_origin or 'the first scan'}: the log's robot poses are "
                    "not in the laser poses' frame, so they give no fixed offset"
                )
        else:
            first_origin = getattr(scan, "origin", "")
        offsets.append(offset)
    if not offsets:
        raise DynslamError(
            "the log gives no laser offset: no scan has both a laser pose and a robot pose "
            "(CARMEN ROBOTLASER1 lines, or a bag with odometry and the base->laser tf, give them)"
        )
    stacked = np.array(offsets)
    mean_turn = math.atan2(float(np.sin(stacked[:, 2]).mean()), float(np.cos(stacked[:, 2]).mean()))
    return np.array([float(stacked[:, 0].mean()), float(stacked[:, 1].mean()), mean_turn])


def _fmt(p: np.ndarray) -> str:
    return f"[{p[0]:.3f} m, {p[1]:.3f} m, {math.degrees(p[2]):.2f} deg]"


def base_poses(laser_poses: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The base's poses (n, 3) from the laser's (n, 3) and the laser's ``offset`` in the base's
    frame (:func:`laser_offset`): ``base = laser ∘ offset⁻¹``."""
    laser_poses = np.asarray(laser_poses, dtype=np.float64).reshape(-1, 3)
    back = between(np.asarray(offset, dtype=np.float64).reshape(3), np.zeros(3))
    return compose(laser_poses, back).reshape(-1, 3)


def _lines(fmt: str, stamps: np.ndarray, poses: np.ndarray) -> Iterable[str]:
    if fmt == "poses":
        yield "# stamp x y theta\n"
        for s, (x, y, t) in zip(stamps.tolist(), poses.tolist()):
            yield f"{s!r} {x!r} {y!r} {t!r}\n"
    elif fmt == "tum":
        yield "# stamp x y z qx qy qz qw\n"
        for s, (x, y, t) in zip(stamps.tolist(), poses.tolist()):
            yield f"{s!r} {x!r} {y!r} 0.0 0.0 0.0 {math.sin(t / 2)!r} {math.cos(t / 2)!r}\n"
    elif fmt == "kitti":
        for x, y, t in poses.tolist():
            c, s = math.cos(t), math.sin(t)
            yield f"{c!r} {-s!r} 0.0 {x!r} {s!r} {c!r} 0.0 {y!r} 0.0 0.0 1.0 0.0\n"
    else:
        raise DynslamError(f"trajectory format {fmt!r} is not one of {', '.join(TRAJECTORY_FORMATS)}")


def write_trajectory(
    out: str | Path | IO[str], stamps: np.ndarray, poses: np.ndarray, fmt: str = "tum"
) -> None:
    """Write planar poses ``[x, y, theta]`` (n, 3) stamped ``stamps`` (n,) in ``fmt``
    (:data:`TRAJECTORY_FORMATS`, see the module docstring) to a path or an open text stream."""
    if fmt not in TRAJECTORY_FORMATS:
        raise DynslamError(f"trajectory format {fmt!r} is not one of {', '.join(TRAJECTORY_FORMATS)}")
    stamps, poses = check_trajectory(stamps, poses)
    if isinstance(out, (str, Path)):
        with Path(out).open("w", encoding="utf-8") as stream:
            stream.writelines(_lines(fmt, stamps, poses))
    else:
        out.writelines(_lines(fmt, stamps, poses))


def read_trajectory(path: str | Path, fmt: str = "tum") -> tuple[np.ndarray, np.ndarray]:
    """Read a file :func:`write_trajectory` wrote (or any planar TUM/KITTI file):
    ``(stamps (n,), poses (n, 3))``. KITTI files have no stamps: they are 0, 1, 2, ...

    The yaw of a TUM line is that of its quaternion's rotation about +z, of a KITTI line
    ``atan2(r21, r11)``; a pose that is not planar (rotation off the z axis by more than 1e-6,
    or z not 0) raises :class:`~dynslam.errors.LogFormatError` naming the line.
    """
    path = Path(path)
    columns = {"poses": 4, "tum": 8, "kitti": 12}.get(fmt)
    if columns is None:
        raise DynslamError(f"trajectory format {fmt!r} is not one of {', '.join(TRAJECTORY_FORMATS)}")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise DynslamError(f"{path}: cannot read: {e.strerror}") from e
    stamps: list[float] = []
    poses: list[tuple[float, float, float]] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise LogFormatError(path, number, f"not numbers: {line[:60]!r}") from None
        if len(values) != columns:
            raise LogFormatError(path, number, f"expected {columns} numbers ({fmt}), got {len(values)}")
        if fmt == "poses":
            stamps.append(values[0])
            poses.append((values[1], values[2], values[3]))
        elif fmt == "tum":
            s, x, y, z, qx, qy, qz, qw = values
            if abs(z) > 1e-6 or abs(qx) > 1e-6 or abs(qy) > 1e-6:
                raise LogFormatError(path, number, "not a planar pose (z, qx or qy not 0)")
            stamps.append(s)
            yaw = 2.0 * math.atan2(qz, qw)
            poses.append((x, y, math.atan2(math.sin(yaw), math.cos(yaw))))
        else:
            r11, r12, r13, x, r21, r22, r23, y, r31, r32, r33, z = values
            if max(abs(r13), abs(r23), abs(r31), abs(r32), abs(r33 - 1.0), abs(z)) > 1e-6:
                raise LogFormatError(path, number, "not a planar pose (rotation off the z axis, or z not 0)")
            stamps.append(float(len(stamps)))
            poses.append((x, y, math.atan2(r21, r11)))
    return np.array(stamps, dtype=np.float64), np.array(poses, dtype=np.float64).reshape(-1, 3)
