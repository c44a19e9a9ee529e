"""Pictures of a run, which only read :mod:`dynslam.records`: the rerun recording
(:mod:`~dynslam.viz.rerun`) and the summary picture and table (:mod:`~dynslam.viz.summary`)."""

from dynslam.viz.rerun import NullVisualizer, RerunVisualizer, Visualizer, grid_to_grey, track_color

__all__ = ["NullVisualizer", "RerunVisualizer", "Visualizer", "grid_to_grey", "track_color"]
