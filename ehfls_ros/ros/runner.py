"""A node process: start-up (priority, middleware profile, rclpy), the loop on the sample
grid, and a clean stop that closes every node with rclpy still up."""

from __future__ import annotations

import gc
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
import rclpy.utilities
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..core.errors import EhflsError
from ..interface import DEFAULT_NAMESPACE
from ..parameters import describe
from .bus import process_bus, reset_process_bus
from .clock import reset_shared_ticks, spin_once_on_grid
from .sched import apply_realtime_priority


def write_json(path: str, data: dict[str, Any]) -> None:
    """A node's statistics at shutdown (nothing when ``path`` is empty)."""
    if path:
        Path(path).write_text(json.dumps(data, indent=1) + "\n")


DELIVER_WITHIN = 1.0  # s, at most, for the readers to acknowledge a process's last messages
END_CHECK_PERIOD = 0.01  # s between the loop's checks of the context and the nodes' ends


def deliver(nodes: Sequence[Node], within: float) -> bool:
    """Wait until every reliable publisher of ``nodes`` has what it published acknowledged by
    its readers, ``within`` s at most in all; whether they all were (the topics that were
    not, said on stderr). A reliable writer destroyed before that loses what it has not
    delivered: the plant's last status (its halt, said as the run ends) was missing from the
    bag of one run in four, the controller's reaction to it there. A best-effort publisher
    answers at once; a reader that is stopped or killed costs the wait, never more than
    ``within``."""
    deadline = time.monotonic() + within
    missing = []
    for n in nodes:
        for pub in n.publishers:
            left = max(0.0, deadline - time.monotonic())
            try:
                acked = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # a context shut down, a middleware error: on the way out, no raise
                acked = False
            if not acked:
                missing.append(pub.topic_name)
    if missing and rclpy.utilities.ok():
        print(f"ehfls: not acknowledged by every reader within {within:g} s: "
              f"{', '.join(sorted(set(missing)))}", file=sys.stderr)
    return not missing


def make_executor() -> Any:
    """EventsExecutor (about 2.5x less CPU here); set EHFLS_EXECUTOR=single to fall back."""
    choice = os.environ.get("EHFLS_EXECUTOR", "events")
    if choice == "events":
        try:
            from rclpy.experimental.events_executor import EventsExecutor

            return EventsExecutor()
        except Exception as exc:
            print(f"ehfls: EventsExecutor unavailable ({exc}); using SingleThreadedExecutor",
                  file=sys.stderr)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def die_with_launcher() -> None:
    """Started by ``ehfls launch``: end (SIGTERM) when the launcher ends, so no node outlives
    it. Done here, after exec: a preexec_fn is unsafe when the launcher has threads."""
    parent = os.environ.get("EHFLS_PARENT_PID")
    if not parent:
        return
    try:
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    except OSError:
        return
    if os.getppid() != int(parent):  # the launcher is already gone
        os.kill(os.getpid(), signal.SIGTERM)


MIDDLEWARE_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"


def use_middleware_profile() -> None:
    """Load config/fastdds.xml (a shared-memory queue deep enough for a catch-up burst, a
    1 s participant lease) unless a Fast DDS profile file is already set. Before rclpy.init,
    in every process of the project that joins the graph (nodes, tools, player)."""
    from ..core.params import config_dir

    profile = config_dir() / "fastdds.xml"
    if profile.is_file() and not os.environ.get(MIDDLEWARE_PROFILE_ENV):
        os.environ[MIDDLEWARE_PROFILE_ENV] = str(profile)


def node_help(node: str, args: list[str] | None = None) -> bool:
    """``--help`` or ``-h`` before any ``--ros-args``: print the node's parameters, True."""
    argv = list(sys.argv[1:] if args is None else args)
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "--help" in own or "-h" in own:
        print(describe(node))
        return True
    return False


def run_nodes(factories: list[Callable[[list[str] | None], Node]], args: list[str] | None = None
              ) -> int:
    """Create the nodes, spin them on one executor until shutdown (SIGINT), clean up.

    A configuration error prints one line and returns 2 (no traceback). Without a namespace
    remap the nodes run in the default namespace ``/ehfls``. The process runs at normal
    priority unless EHFLS_RT_PRIORITY asks for SCHED_FIFO (the launcher sets it for the
    rig's processes; ``ehfls run --rt-priority N`` by hand).
    """
    args = list(sys.argv if args is None else args)
    if not any(a.startswith("__ns:=") for a in args):
        args += ["--ros-args", "-r", f"__ns:={DEFAULT_NAMESPACE}"]
    if not os.environ.get("EHFLS_PARENT_PID"):  # started by hand: a node's own checks first
        for factory in factories:
            preflight = getattr(factory, "preflight", None)
            if preflight is not None:
                try:
                    preflight(args)
                except EhflsError as exc:
                    print(f"ehfls: {exc}", file=sys.stderr)
                    return 2
    # before rclpy.init: the middleware's threads inherit it
    apply_realtime_priority()
    use_middleware_profile()
    # SIGINT and SIGTERM end the loop, and the nodes close with rclpy still up: rclpy's own
    # SIGINT handler shuts the context down at once, and a timer already queued then fails
    # on it
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)

    stop = {"requested": False}

    def _terminate(_sig: int, _frame: object) -> None:
        stop["requested"] = True  # stats written, bag closed, as at the end of a run

    signal.signal(signal.SIGINT, _terminate)
    signal.signal(signal.SIGTERM, _terminate)
    die_with_launcher()
    nodes: list[Node] = []
    executor = None
    reset_process_bus(deferred=True)
    reset_shared_ticks()
    try:
        for factory in factories:
            nodes.append(factory(args))
        process_bus().open()  # the readers of the topics no node of this process publishes
        executor = make_executor()
        for n in nodes:
            executor.add_node(n)
        # the start-up's objects (modules, nodes, the middleware's) out of the cyclic
        # collector's reach: a full collection over them stalls the 1 kHz loop by 10-30 ms
        # on this machine (docs/decisions/013-composed-rig.md); the loop allocates no cycles
        # numpy's first percentile imports numpy.ma (8-20 ms here): not in the loop
        np.percentile(np.zeros(2), 50)
        gc.collect()
        gc.freeze()
        # the nodes that decide an end (finished None: one that serves whatever comes)
        ending = [n for n in nodes if getattr(n, "finished", False) is not None]
        check_at = 0.0
        while True:
            # whether to go on, every END_CHECK_PERIOD, not every turn (two or three turns a
            # sample at 1 kHz: rclpy's ok() and the nodes' ends were 3 % of the rig's process)
            now = time.monotonic()
            if now >= check_at:
                if not (rclpy.utilities.ok() and not stop["requested"] and not (
                        ending and all(getattr(n, "finished", False) for n in ending))):
                    break
                check_at = now + END_CHECK_PERIOD
            spin_once_on_grid(executor, 0.1)
        return 0
    except EhflsError as exc:
        print(f"ehfls: {exc}", file=sys.stderr)
        return 2
    except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
        # a bad `-p` or params-file value, refused by the parameter's descriptor
        print(f"ehfls: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    except Exception as exc:
        if rclpy.utilities.ok():
            raise
        del exc
        return 0
    finally:
        process_bus().close()  # drains the batch readers first: the recorder gets the last messages
        for n in nodes:
            close = getattr(n, "close", None)
            if close is not None:
                close()
        deliver(nodes, DELIVER_WITHIN)
        for n in nodes:
            n.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.utilities.try_shutdown()
