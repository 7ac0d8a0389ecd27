"""The numeric core: rig model, disturbance actuator, references, controllers, metrics,
offline simulator. No ROS imports."""
