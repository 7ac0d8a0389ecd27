"""``ehfls param`` and ``ehfls topic``: what a user checks and changes while a graph runs
(the package's stand-ins for ros2 param / ros2 topic, which are not installable here)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import rclpy
import rclpy.utilities
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.node import Node

from .core.errors import EhflsError
from .core.schema import load_yaml_text
from .interface import qualify
from .ros.messages import message_class
from .ros.qos import RECORDER_QOS, SIGNAL_QOS
from .ros.runner import make_executor, use_middleware_profile

__all__ = ["GraphClient", "ToolError", "message_class", "parse_value", "qualify", "to_plain"]

DISCOVERY_WAIT = 2.5  # s: the graph needs this long to be discovered here


class ToolError(EhflsError):
    """A graph tool could not reach its node or topic."""


def _value_msg(value: Any) -> ParameterValue:
    v = ParameterValue()
    if isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        v.type, v.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, list) and all(isinstance(x, float) for x in value):
        v.type, v.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, value
    elif isinstance(value, list) and all(isinstance(x, int) for x in value):
        v.type, v.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, value
    else:
        raise ToolError(f"unsupported parameter value {value!r}")
    return v


def _from_value_msg(v: ParameterValue) -> Any:
    t = v.type
    readers: dict[int, Callable[[], Any]] = {
        ParameterType.PARAMETER_BOOL: lambda: v.bool_value,
        ParameterType.PARAMETER_INTEGER: lambda: v.integer_value,
        ParameterType.PARAMETER_DOUBLE: lambda: v.double_value,
        ParameterType.PARAMETER_STRING: lambda: v.string_value,
        ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(v.double_array_value),
        ParameterType.PARAMETER_INTEGER_ARRAY: lambda: list(v.integer_array_value),
        ParameterType.PARAMETER_STRING_ARRAY: lambda: list(v.string_array_value),
        ParameterType.PARAMETER_BOOL_ARRAY: lambda: list(v.bool_array_value),
        ParameterType.PARAMETER_NOT_SET: lambda: None,
    }
    return readers.get(t, lambda: None)()


class GraphClient:
    """A short-lived node for one tool call (context manager)."""

    def __init__(self) -> None:
        self._own = not rclpy.utilities.ok()
        if self._own:
            use_middleware_profile()  # the rig's transport and lease (config/fastdds.xml)
            rclpy.init(args=["ehfls-tool", "--ros-args", "--log-level", "warn"])
        self.node = Node(f"ehfls_tool_{int(time.time() * 1e3) % 1_000_000}")

    def __enter__(self) -> GraphClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.node.destroy_node()
        if self._own:
            rclpy.utilities.try_shutdown()

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 5.0) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise ToolError(f"no service {name} (is the node running? namespace?)")
            future = client.call_async(request)
            rclpy.spin_until_future_complete(self.node, future, timeout_sec=timeout)
            if not future.done() or future.result() is None:
                raise ToolError(f"{name}: no answer within {timeout:g} s")
            return future.result()
        finally:
            self.node.destroy_client(client)

    # -- parameters -------------------------------------------------------------------------
    def param_list(self, node: str) -> list[str]:
        req = ListParameters.Request()
        return sorted(self.call(ListParameters, f"{node}/list_parameters", req).result.names)

    def param_get(self, node: str, name: str) -> Any:
        req = GetParameters.Request(names=[name])
        values = self.call(GetParameters, f"{node}/get_parameters", req).values
        if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
            raise ToolError(f"{node} has no parameter {name!r}")
        return _from_value_msg(values[0])

    def param_set(self, node: str, name: str, value: Any) -> tuple[bool, str]:
        # `-5` for a double parameter means -5.0, as a user typing it means
        if isinstance(value, int) and not isinstance(value, bool):
            try:
                if isinstance(self.param_get(node, name), float):
                    value = float(value)
            except ToolError:
                pass
        req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=_value_msg(value))])
        res = self.call(SetParameters, f"{node}/set_parameters", req).results[0]
        return bool(res.successful), str(res.reason)

    # -- topics -----------------------------------------------------------------------------
    def topics(self, wait: float = DISCOVERY_WAIT) -> list[tuple[str, list[str]]]:
        end = time.monotonic() + wait
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return sorted(self.node.get_topic_names_and_types())

    def topic_type(self, topic: str, wait: float = DISCOVERY_WAIT) -> Any:
        end = time.monotonic() + wait
        while time.monotonic() < end:
            for name, types in self.node.get_topic_names_and_types():
                if name == topic and types:
                    return message_class(types[0])
            rclpy.spin_once(self.node, timeout_sec=0.05)
        raise ToolError(f"no publisher on {topic}")

    def hz(self, topic: str, seconds: float) -> tuple[int, float]:
        count, rate = self._rates([topic], seconds)[topic]
        return count, rate

    def hz_many(self, topics: list[str], seconds: float) -> dict[str, float]:
        """Mean message rate of several topics over the same window."""
        return {t: rate for t, (_, rate) in self._rates(topics, seconds).items()}

    def _rates(self, topics: list[str], seconds: float) -> dict[str, tuple[int, float]]:
        # raw subscriptions with a 2 s queue on the events executor: a tool that cannot keep
        # up at 1 kHz (this machine, the graph running beside it) must not report its own lag
        # as the topic's rate
        arrivals: dict[str, list[float]] = {t: [] for t in topics}
        def arrived(key: str) -> Callable[[Any], None]:
            return lambda _m: arrivals[key].append(time.monotonic())

        subs = [self.node.create_subscription(self.topic_type(t), t, arrived(t), RECORDER_QOS,
                                              raw=True) for t in topics]
        executor = make_executor()
        executor.add_node(self.node)
        try:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
        finally:
            executor.remove_node(self.node)
            executor.shutdown()
            for sub in subs:
                self.node.destroy_subscription(sub)
        return {t: (len(a), (len(a) - 1) / (a[-1] - a[0]) if len(a) > 1 else 0.0)
                for t, a in arrivals.items()}

    def echo(self, topic: str, count: int, timeout: float) -> list[Any]:
        cls = self.topic_type(topic)
        got: list[Any] = []
        self.node.create_subscription(cls, topic, got.append, SIGNAL_QOS)
        end = time.monotonic() + timeout
        while len(got) < count and time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return got[:count]


def to_plain(msg: Any) -> Any:
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: to_plain(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ == "array":
        return [to_plain(x) for x in msg]
    if isinstance(msg, bytes):
        return int.from_bytes(msg, "little") if len(msg) == 1 else list(msg)
    return msg


def parse_value(text: str) -> Any:
    """A parameter value as `ros2 param set` reads it (YAML: 1e3 is a float, true a bool);
    text that is not YAML (``[{``) is the string itself, for the node to judge."""
    import yaml

    try:
        value = load_yaml_text(text)
    except yaml.YAMLError:
        return text
    return text if value is None else value
