"""Navigation among moving people: its parameters (:mod:`~dynslam.navigation.config`) and the
decisions of one robot, one cycle at a time (:mod:`~dynslam.navigation.navigator`); the searching
is in the Rust core (``_core.NavMap``, ``_core.choose_velocity``)."""

from dynslam.navigation.config import NavigationConfig
from dynslam.navigation.navigator import Navigator, NavStep

__all__ = ["NavStep", "NavigationConfig", "Navigator"]
