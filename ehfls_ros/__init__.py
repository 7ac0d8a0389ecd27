"""ehfls_ros: an emulated electro-hydraulic force loading test rig on ROS 2."""

__version__ = "0.2.0"
