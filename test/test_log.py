"""NodeLog (ros/log.py) logs what rclpy's logger logs, with the same caller, in a subprocess
with rclpy initialised and no node (no middleware traffic)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = r'''
import rclpy
from rclpy.logging import get_logger
from ehfls_ros.ros.log import NodeLog

rclpy.init()
rclpy_log = get_logger("ehfls.logtest")
log = NodeLog(rclpy_log)


def site():
    rclpy_log.warn("the same line")
    log.warn("the same line")
    rclpy_log.error("an error")
    log.error("an error")
    log.debug("below the level")
    for _ in range(3):
        log.info("throttled", throttle_duration_sec=60.0)
    for _ in range(2):
        log.info("not throttled")


site()
rclpy.shutdown()
'''


def _lines() -> list[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RCUTILS_COLORIZED_OUTPUT": "0",
           "RCUTILS_CONSOLE_OUTPUT_FORMAT": "[{severity}] [{name}] {function_name} "
                                            "{file_name}:{line_number}: {message}"}
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         env=env, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return [ln for ln in (out.stdout + out.stderr).splitlines() if "[ehfls.logtest]" in ln]


def test_node_log_writes_rclpy_s_line_with_the_caller_s_place_and_its_throttle():
    lines = _lines()
    # rclpy's line and NodeLog's: the same but for the line number of the call
    strip = [ln.rsplit(":", 1)[0].rsplit(":", 1)[0] + ":" + ln.rsplit(":", 1)[1] for ln in lines]
    assert strip[0] == strip[1] == f"[WARN] [ehfls.logtest] site {ROOT}/<string>: the same line", lines
    assert strip[2] == strip[3] == f"[ERROR] [ehfls.logtest] site {ROOT}/<string>: an error", lines
    numbers = [int(ln.split(":")[-2]) for ln in lines[:4]]
    assert numbers == [numbers[0], numbers[0] + 1, numbers[0] + 2, numbers[0] + 3], lines
    # below the logger's level nothing; a throttled site once; an unthrottled one each time
    assert [ln.split(": ", 1)[1] for ln in lines[4:]] == ["throttled", "not throttled",
                                                          "not throttled"], lines
