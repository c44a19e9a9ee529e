"""What the simulator knows and the robot does not, for scoring a simulated run: where the robot
starts, the collisions between its footprint and the movers', and the static world
(:class:`StaticTruth`). The closed loop and the simulated robot measure with the same rules."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.geometry import to_body
from dynslam.records import GridSnapshot

__all__ = [
    "COLLISION_GAP",
    "PERSON_RADIUS",
    "CollisionMonitor",
    "StaticTruth",
    "cart_sizes",
    "footprint_gap",
    "start_pose",
]

#: Footprint radius (m) of a person in the collision metric: legs or body of 0.22 m with swing.
PERSON_RADIUS = 0.25
#: Footprints closer than this (m) count as a collision, as the issue defines it.
COLLISION_GAP = 0.1


def start_pose(sim: _core.Simulator) -> tuple[float, float, float]:
    """The scenario's sensor pose, or the start of its scripted sensor path."""
    return sim.start_pose


def cart_sizes(sim: _core.Simulator) -> dict[int, tuple[float, float]]:
    """(length, width) of each cart of the world, by mover id."""
    return {int(m["id"]): (float(m["size"][0]), float(m["size"][1])) for m in sim.movers() if m["kind"] == "cart"}


def footprint_gap(
    mover: dict[str, Any], size: tuple[float, float] | None, robot: Sequence[float] | np.ndarray, robot_radius: float
) -> float:
    """Gap (m) between the robot's disc and a mover's footprint: a person's disc of
    PERSON_RADIUS, or a cart's box of ``size`` (length, width) along its heading."""
    if size is None:
        x, y, _ = mover["pose"]
        return math.hypot(robot[0] - x, robot[1] - y) - PERSON_RADIUS - robot_radius
    along, across = to_body(mover["pose"], robot[:2])
    ox = max(abs(along) - size[0] / 2.0, 0.0)
    oy = max(abs(across) - size[1] / 2.0, 0.0)
    return math.hypot(ox, oy) - robot_radius


class CollisionMonitor:
    """Collision episodes of one robot: a mover's footprint (:func:`footprint_gap`) closer than
    :data:`COLLISION_GAP` to the robot's disc of ``robot_radius`` begins one, counted once until
    they part."""

    def __init__(self, sim: _core.Simulator, robot_radius: float) -> None:
        self.robot_radius = robot_radius
        self.cart_sizes = cart_sizes(sim)
        #: Smallest gap (m) seen, and the episodes begun.
        self.min_gap = math.inf
        self.collisions = 0
        self._in_contact: set[int] = set()

    def update(self, movers: Iterable[dict[str, Any]], robot: Sequence[float] | np.ndarray) -> list[tuple[int, float]]:
        """The movers (a scan's ``movers``) against the robot's true pose now: ``(id, gap)`` of
        each collision that begins."""
        touching: dict[int, float] = {}
        for m in movers:
            gap = footprint_gap(m, self.cart_sizes.get(int(m["id"])), robot, self.robot_radius)
            self.min_gap = min(self.min_gap, gap)
            if gap < COLLISION_GAP:
                touching[int(m["id"])] = gap
        began = [(i, g) for i, g in touching.items() if i not in self._in_contact]
        self._in_contact = set(touching)
        self.collisions += len(began)
        return began


class StaticTruth:
    """The static world as the simulator knows it, on a 0.1 m grid: clearance, the shortest
    path, and the free space a robot of ``robot_radius`` can reach from ``start``."""

    RESOLUTION = 0.1

    def __init__(self, sim: _core.Simulator, start: np.ndarray, robot_radius: float) -> None:
        bounds = sim.static_bounds()
        if bounds is None:
            raise DynslamError(f"scenario {sim.name}: no static world to navigate in")
        res = self.RESOLUTION
        x0, y0, x1, y1 = bounds[0] - 1.0, bounds[1] - 1.0, bounds[2] + 1.0, bounds[3] + 1.0
        self.origin = (x0, y0)
        self.width = int(math.ceil((x1 - x0) / res))
        self.height = int(math.ceil((y1 - y0) / res))
        self.clearance = sim.static_clearance(self.origin, self.width, self.height, res)
        self.robot_radius = robot_radius
        self.start = (float(start[0]), float(start[1]))
        self.reachable = _core.flood_fill(np.ascontiguousarray(self.clearance > robot_radius), self._cell(*self.start))

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        ix = int(math.floor((x - self.origin[0]) / self.RESOLUTION))
        iy = int(math.floor((y - self.origin[1]) / self.RESOLUTION))
        return (min(max(ix, 0), self.width - 1), min(max(iy, 0), self.height - 1))

    def clearance_at(self, x: float, y: float) -> float:
        """Distance (m) from (x, y) to the nearest static obstacle, to the grid's 0.1 m."""
        ix, iy = self._cell(x, y)
        return float(self.clearance[iy, ix])

    def shortest_path_length(self, start: Sequence[float] | np.ndarray, goal: Sequence[float]) -> float | None:
        """Length (m) of the shortest path for the robot from ``start`` to ``goal`` in the static
        map (A* on this grid, then line-of-sight shortcuts), or None when there is none."""
        classes = np.where(self.clearance <= self.RESOLUTION * 0.71, 100, 0).astype(np.int8)
        config = _core.NavConfig(
            robot_radius=self.robot_radius, inflation_radius=self.robot_radius, cost_scale=0.0, unknown="lethal"
        )
        nav = _core.NavMap.from_classes(classes, self.RESOLUTION, list(self.origin), config=config)
        plan = nav.plan([float(start[0]), float(start[1])], [float(goal[0]), float(goal[1])])
        if plan is None:
            return None
        path = nav.smooth(plan["path"], 0.0)
        return float(np.sum(np.hypot(*np.diff(path, axis=0).T)))

    def coverage(self, grid: GridSnapshot) -> float:
        """Share of the reachable free space that ``grid`` knows (free or occupied)."""
        ys, xs = np.nonzero(self.reachable)
        if len(xs) == 0:
            return 0.0
        wx = self.origin[0] + (xs + 0.5) * self.RESOLUTION
        wy = self.origin[1] + (ys + 0.5) * self.RESOLUTION
        gx = np.floor((wx - grid.origin[0]) / grid.resolution).astype(np.int64)
        gy = np.floor((wy - grid.origin[1]) / grid.resolution).astype(np.int64)
        h, w = grid.cells.shape
        inside = (gx >= 0) & (gx < w) & (gy >= 0) & (gy < h)
        known = np.zeros(len(xs), dtype=bool)
        known[inside] = grid.cells[gy[inside], gx[inside]] != -1
        return float(known.mean())
