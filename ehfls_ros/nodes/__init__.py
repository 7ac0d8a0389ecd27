"""Thin rclpy wrappers around the numeric core (one module per node)."""
