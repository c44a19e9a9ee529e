"""Scoring, which only reads records and files: detections against truth
(:mod:`~dynslam.eval.detections`), SLAM trajectories (:mod:`~dynslam.eval.slam`,
:mod:`~dynslam.eval.trajectories`) and ground truth labelled from a stationary sensor's log
(:mod:`~dynslam.eval.labels`)."""
