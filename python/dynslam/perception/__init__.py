"""Scan in, pose and objects out: SLAM (:mod:`~dynslam.perception.slam`), detection and tracking
(:mod:`~dynslam.perception.detection`, :mod:`~dynslam.perception.persistence`) and the occupancy
grid without the dynamic returns (:mod:`~dynslam.perception.occupancy`)."""
