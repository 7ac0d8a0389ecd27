"""Who runs where: the process groups of a layout, who publishes and subscribes what, and
how many readers each writer is to wait for. Pure (no ROS, no processes)."""

from __future__ import annotations

from ..interface import (
    CLOCK_MODES,
    CONTROLLER,
    DISTURBANCE,
    HOST_NODES,
    LAYOUTS,
    MONITOR,
    PLANT,
    PUBLISHER,
    RECORDER,
    REFERENCE,
    SUBSCRIBERS,
)
from ..ros.sched import RIG_PRIORITY

# Composed: the rig's four nodes in one real-time process, the host PC's in
# another. Every per-sample message of the closed loop is then a function call of the process
# bus (ros/bus.py) and the middleware carries only what the host reads: on two cores the
# grouped layout's eleven middleware deliveries a sample do not fit in 1 ms
# (docs/decisions/013-composed-rig.md).
COMPOSED = ((PLANT, DISTURBANCE, CONTROLLER, REFERENCE), (MONITOR,))
# Single (the default): the host's nodes in the rig's process as well, as the xPC target's file scopes
# log on the target; no per-sample message then goes to another process: 0.50-0.58 cores
# against composed's 0.87-1.01 on two cores (docs/decisions/016-single-process-rig.md). The
# recorder and the monitor take each sample after the controller's command for it (ros/bus.py).
SINGLE = ((PLANT, DISTURBANCE, CONTROLLER, REFERENCE, MONITOR),)
# Grouped as the real rig's boxes: the hardware (load side and disturbance cylinder), the
# real-time target's software (controller and its reference generator), the host PC (monitor,
# recorder). The plant and the controller are in separate processes (the rig's I/O boundary:
# a crashed controller must not take the hardware down). docs/decisions/005-process-placement.md
GROUPED = ((PLANT, DISTURBANCE), (CONTROLLER, REFERENCE), (MONITOR,))
PER_NODE = ((PLANT,), (DISTURBANCE,), (REFERENCE,), (CONTROLLER,), (MONITOR,))
# SCHED_FIFO of the rig's processes by clock mode: 50, as ros2_control's default, in both
# (docs/decisions/006-priorities.md)
DEFAULT_RT_PRIORITY = dict.fromkeys(CLOCK_MODES, RIG_PRIORITY)

# interface.LAYOUTS' processes, in its order: composed, single, grouped, per-node
LAYOUT_GROUPS: dict[str, tuple[tuple[str, ...], ...]] = dict(
    zip(LAYOUTS, (COMPOSED, SINGLE, GROUPED, PER_NODE), strict=True))

Groups = list[list[str]]


def groups(layout: str, recorder: bool, external_controller: bool = False,
           part: str = "all") -> Groups:
    """The processes of a layout, each a list of node names; the recorder with the host's
    monitor (grouped) or in a process of its own (per-node). An external controller is a
    process of its own (``[controller]``), counted as a reader but not started here. Single
    over two hosts (``part`` rig or host) is one process on each: composed's."""
    if layout == "single" and part != "all":
        layout = "composed"
    out = [list(g) for g in LAYOUT_GROUPS[layout]]
    if recorder:
        if layout == "per-node":
            out.append([RECORDER])
        else:
            next(g for g in out if MONITOR in g).append(RECORDER)
    if external_controller:
        out = [[n for n in g if n != CONTROLLER] for g in out]
        out = [g for g in out if g] + [[CONTROLLER]]
    return out


def expected_readers(topic: str, groups: Groups, viewed: tuple[str, ...] = ()
                     ) -> tuple[int, int]:
    """(middleware readers, subscribers in the publisher's own process) of ``topic`` when
    the nodes run in these process groups: one reader per other process with subscribers
    (they share it, ProcessBus), none for the publisher's own process (delivered there
    without the middleware); one more if a view (a process of its own) reads the topics
    ``viewed`` and is to be waited for."""
    home = next((g for g in groups if PUBLISHER[topic] in g), [])
    subscribers = SUBSCRIBERS[topic]
    remote = sum(1 for g in groups if g is not home and any(n in g for n in subscribers))
    return remote + (topic in viewed), sum(1 for n in subscribers if n in home)


def started(groups: Groups, external_controller: bool, part: str = "all") -> Groups:
    """The groups the launcher starts: not the external controller's process; of ``part``
    "rig" the groups without a host node, of "host" those with one (the other part runs on
    another machine, counted as here)."""
    out = [g for g in groups if not (external_controller and g == [CONTROLLER])]
    if part == "rig":
        return [g for g in out if not any(n in HOST_NODES for n in g)]
    if part == "host":
        return [g for g in out if any(n in HOST_NODES for n in g)]
    return out


def hosts_with_plant(groups: Groups) -> bool:
    """The host's nodes run in the plant's process (single): they end when it does."""
    return any(PLANT in g and any(n in HOST_NODES for n in g) for g in groups)


def hosts(groups: Groups) -> int:
    """The host nodes (monitor, recorder) that say their progress."""
    return sum(1 for g in groups for n in g if n in HOST_NODES)


def priority(clock: str, group: list[str], rt_priority: int | None) -> int:
    """SCHED_FIFO priority of a process: the rig's processes (plant, disturbance actuator,
    controller, reference generator; with the host's nodes too in the single layout) like
    the xPC target; the host's own (monitor, recorder) none."""
    if all(n in HOST_NODES for n in group):
        return 0
    return DEFAULT_RT_PRIORITY[clock] if rt_priority is None else rt_priority
