"""A node's log lines at the cost of one C call, so that a line logged during a run does not
stall the 1 kHz loop.

rclpy's logger finds the line's caller through ``inspect`` (``getframeinfo`` reads the
caller's source, ``getmodule`` walks ``sys.modules``): with the nodes' modules loaded,
0.83-0.90 ms a call here and 19 ms the first, against 5 us and 20-80 us for this one
(``python bench/log_cost.py``, results/log_cost.json).
:class:`NodeLog` takes the caller from its frame (a few microseconds) and makes the call
rclpy makes, into rcutils: the same output, format, severity filter and logger name. Its
one filter, ``throttle_duration_sec``, is kept per call site on the monotonic clock (rclpy's
keeps it on the wall clock).
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.impl.logging_severity import LoggingSeverity


class NodeLog:
    """The log of one rclpy logger (a node's ``get_logger()``): ``debug``, ``info``,
    ``warn``, ``error`` and ``fatal`` as rclpy's, each returning whether it logged."""

    def __init__(self, logger: Any):
        self._logger = logger
        self.name: str = logger.name
        self._last: dict[tuple[str, int, int], float] = {}  # throttled call sites: last line, s

    def debug(self, message: str, throttle_duration_sec: float | None = None) -> bool:
        return self._log(LoggingSeverity.DEBUG, message, throttle_duration_sec)

    def info(self, message: str, throttle_duration_sec: float | None = None) -> bool:
        return self._log(LoggingSeverity.INFO, message, throttle_duration_sec)

    def warn(self, message: str, throttle_duration_sec: float | None = None) -> bool:
        return self._log(LoggingSeverity.WARN, message, throttle_duration_sec)

    warning = warn

    def error(self, message: str, throttle_duration_sec: float | None = None) -> bool:
        return self._log(LoggingSeverity.ERROR, message, throttle_duration_sec)

    def fatal(self, message: str, throttle_duration_sec: float | None = None) -> bool:
        return self._log(LoggingSeverity.FATAL, message, throttle_duration_sec)

    def _log(self, severity: LoggingSeverity, message: str, throttle: float | None) -> bool:
        if not self._logger.is_enabled_for(severity):
            return False
        caller = sys._getframe(2)  # the frame that called debug() ... fatal()
        code = caller.f_code
        if throttle is not None:
            site = (code.co_filename, caller.f_lineno, caller.f_lasti)  # as rclpy's
            now = time.monotonic()
            last = self._last.get(site)
            if last is not None and now - last < throttle:
                return False
            self._last[site] = now
        _rclpy.rclpy_logging_rcutils_log(severity, self.name, str(message), code.co_name,
                                         os.path.abspath(code.co_filename), caller.f_lineno)
        return True


def logger(node: Any) -> NodeLog:
    """The node's log (one per node)."""
    log = getattr(node, "_ehfls_log", None)
    if log is None:
        log = node._ehfls_log = NodeLog(node.get_logger())
    return log
