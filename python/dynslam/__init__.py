"""dynslam: 2D lidar mapping among moving people, with a Rust core.

The package reads logs (:mod:`dynslam.io.datasets`), simulates scenarios with ground truth
(:mod:`dynslam.sim`) and scores detections (:mod:`dynslam.eval.detections`).
"""

from dynslam._core import __version__
from dynslam.errors import DynslamError, LogFormatError
from dynslam.perception.detection import Detector, DetectorConfig, DynamicObject, TrackerConfig
from dynslam.perception.slam import Slam

__all__ = [
    "Detector",
    "DetectorConfig",
    "DynamicObject",
    "DynslamError",
    "LogFormatError",
    "Slam",
    "TrackerConfig",
    "__version__",
]
