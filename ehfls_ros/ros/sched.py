"""Real-time scheduling of a node process (no ROS imports: the launcher uses it too).

The rig's processes run under SCHED_FIFO, as the xPC target ran its model at real-time
priority: then neither the host side (monitor, recorder) nor anything else on the machine
delays a tick (docs/decisions/006-priorities.md). The launcher sets the priority of each process
(RIG_PRIORITY for the rig's unless ``--rt-priority`` says otherwise); a node started by hand runs
at normal priority unless asked (``EHFLS_RT_PRIORITY``, or ``ehfls run --rt-priority N``).
"""

from __future__ import annotations

import os
import sys

RT_PRIORITY_ENV = "EHFLS_RT_PRIORITY"
# the rig's processes under the launcher, as ros2_control's default (at normal priority, NAFBC
# runs started by hand ended in the force limit here)
RIG_PRIORITY = 50


def apply_realtime_priority(default: int = 0) -> int:
    """Run this process under SCHED_FIFO at the priority in EHFLS_RT_PRIORITY (1-99; 0:
    normal scheduling; unset: ``default``). Called before rclpy.init, so that the
    middleware's threads, created later, inherit it. Returns the priority in effect; a
    refusal is one line on stderr and the node runs at normal priority."""
    text = os.environ.get(RT_PRIORITY_ENV, "").strip() or str(default)
    if text == "0":
        return 0
    try:
        priority = int(text)
        if not 1 <= priority <= 99:
            raise ValueError
    except ValueError:
        print(f"ehfls: {RT_PRIORITY_ENV}={text!r} is not a priority 1-99; normal scheduling",
              file=sys.stderr)
        return 0
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        print(f"ehfls: SCHED_FIFO priority {priority} refused ({exc.strerror}); normal "
              f"scheduling (needs root or CAP_SYS_NICE / an rtprio limit; {RT_PRIORITY_ENV}=0 "
              "asks for none)", file=sys.stderr)
        return 0
    return priority


def realtime_priority() -> int:
    """The SCHED_FIFO priority this process runs at (0: normal scheduling)."""
    return os.sched_getparam(0).sched_priority if os.sched_getscheduler(0) == os.SCHED_FIFO else 0

