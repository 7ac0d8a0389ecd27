"""The ROS runtime the nodes run on: one concern per module.

``qos`` the rclpy profiles of the interface's QoS; ``clock`` the graph clock, stamps and the
process's sample-grid tick; ``bus`` the per-sample transport within a process; ``handshake``
the hosts' progress on ``host_progress``; ``params`` schema-driven parameters; ``wire`` the
CDR encoders and decoders of the per-sample messages; ``sched`` real-time scheduling;
``runner`` a process's start-up, loop and clean stop.
"""
