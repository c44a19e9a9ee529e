"""The robot's devices: the lidar over TCP (:mod:`~dynslam.devices.lidar`) and the LoRa command
link (:mod:`~dynslam.devices.radio`), each with the other end for tests and the simulated robot."""
