"""Scan in, pose and objects out: SLAM (:mod:`~dynslam.perception.slam`), detection and tracking
(:mod:`~dynslam.perception.detection`, :mod:`~dynslam.perception.persistence`), the occupancy
grid without the dynamic returns (:mod:`~dynslam.perception.occupancy`), and the three together
for one robot, a scan at a time (:mod:`~dynslam.perception.perception`)."""
