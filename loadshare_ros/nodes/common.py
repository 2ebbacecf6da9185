"""What every loadshare_ros node shares: QoS profiles, parameters from config dataclasses,
diagnostics and the main entry point."""

from __future__ import annotations

import os
import sys
import traceback
from collections.abc import Callable
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions

from loadshare_ros.core.params import param_specs
from loadshare_ros.node_table import IDLE_ENV, NAMESPACE
from loadshare_ros.processes import die_with_parent, stacks_on_request

# Sensor data: best effort, the newest two frames. A frame that comes while one is processed
# waits, so a node that keeps up on average loses none to a moment without a core (another
# node's burst, a driver sending two at once): one late frame costs up to a period of latency,
# not the frame. A node that falls further behind drops the older frames instead of queueing.
SENSOR_QOS = QoSProfile(
    depth=2,
    history=HistoryPolicy.KEEP_LAST,
    reliability=qos_profile_sensor_data.reliability,
    durability=qos_profile_sensor_data.durability,
)
# The sensor-data entities take ROS 2's standard QoS override parameters
# (qos_overrides.<topic>.<publisher|subscription>.<history|depth|reliability>, read at start-up):
# a replay that must see every frame makes them reliable with a queue (``replay_overrides``).
SENSOR_OVERRIDES = QoSOverridingOptions.with_default_policies()
# Results: reliable and transient local, so late subscribers (RViz, other stacks, a restarted
# node) receive the last value.
LATCHED_QOS = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# The planners' subscriptions to the latched topics republished with every frame (support_plane,
# human_grasp): they keep the first message and replan only once a later one moved
# (latched.replans). Through a queue of one, a planner busy or waiting for a core (it runs
# under SCHED_IDLE) would keep whichever message came last before it woke: a replay would not
# repeat. A queue of a second of frames keeps the order, each queued message costs a comparison.
PER_FRAME_QOS = QoSProfile(
    depth=30,
    history=HistoryPolicy.KEEP_LAST,
    reliability=LATCHED_QOS.reliability,
    durability=LATCHED_QOS.durability,
)

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
PARAMETER_TYPES = frozenset(t.value for t in Parameter.Type)

# A per-frame stamp this far behind the newest one seen starts a new recording (a looped bag, a
# restarted driver): the stateful nodes forget what they latched (``StampClock``).
STAMP_JUMP = 1.0  # [s]


class StampClock:
    """The newest header stamp of a node's per-frame input, and whether a stamp jumped back."""

    def __init__(self) -> None:
        self.newest: int | None = None  # [ns]

    def jumped_back(self, ns: int) -> float:
        """How far [s] the stamp ``ns`` (``conversions.stamp_ns``) lies behind the newest stamp,
        when that is more than ``STAMP_JUMP`` (it becomes the newest); 0.0 otherwise."""
        behind = 0.0 if self.newest is None else (self.newest - ns) / 1e9
        if self.newest is None or ns > self.newest or behind > STAMP_JUMP:
            self.newest = ns
        return behind if behind > STAMP_JUMP else 0.0

    def clear(self) -> None:
        self.newest = None


class LoadshareNode(Node):
    """A node whose parameters are the fields of a core config dataclass.

    Parameters are declared with their descriptions and ranges, validated by the dataclass at
    start-up (an invalid value raises ``ValueError`` before the node does anything) and on every
    change (an invalid change is rejected with the dataclass's reason, the old config stays).
    Subclasses read ``self.config`` and may override ``on_config(config)`` to react to changes.
    """

    def __init__(self, name: str, config_cls: type, **kwargs: Any) -> None:
        super().__init__(name, namespace=NAMESPACE, **kwargs)
        self._config_cls = config_cls
        self._specs = {s.name: s for s in param_specs(config_cls)}
        for spec in self._specs.values():
            self.declare_parameter(spec.name, _ros_value(spec.default), _descriptor(spec))
        self.config = self._build({})
        for spec in self._specs.values():
            self.get_logger().info(f"{spec.name} = {getattr(self.config, spec.field)!r}")
        self.diagnostics = Diagnostics(self)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for srv in self.services:
            if srv.srv_type in (SetParameters, SetParametersAtomically):
                srv.callback = self._known_types_only(srv.callback, srv.srv_type is SetParameters)

    def create_subscription(self, msg_type, topic: str, callback: Callable, qos_profile, **kwargs):
        """rclpy's, with the callback guarded (``guarded``)."""
        return super().create_subscription(
            msg_type, topic, self.guarded(callback, topic), qos_profile, **kwargs
        )

    def guarded(self, callback: Callable, what: str) -> Callable:
        """``callback``, with any exception it lets through reported as a bug.

        The nodes turn bad input into diagnostics themselves; an exception that reaches here is
        a fault of the code. It is logged with its traceback and reported as an ERROR
        diagnostic (counted as ``bugs``), and the node stays up for the next message.
        """

        def run_guarded(*args):
            try:
                return callback(*args)
            except Exception as exc:  # the point: no exception ends the node
                self.get_logger().error(f"bug while handling {what}: {exc!r}\n{traceback.format_exc()}")
                self.diagnostics.count("bugs")
                self.diagnostics.report(
                    ERROR, f"bug while handling {what}: {type(exc).__name__}: {exc} (traceback in the log)"
                )
                return None

        return run_guarded

    def _build(self, changes: dict[str, Any]) -> Any:
        values = {}
        for spec in self._specs.values():
            value = changes.get(spec.name, self.get_parameter(spec.name).value)
            values[spec.field] = tuple(value) if isinstance(spec.default, tuple) else value
        return self._config_cls(**values)

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        if any(not p.name for p in params):  # rclpy's check of undeclared names lets "" through
            self.get_logger().error("rejected a parameter change without a name")
            return SetParametersResult(successful=False, reason="a parameter needs a name")
        changes = {p.name: p.value for p in params if p.name in self._specs}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            config = self._build(changes)
        except (ValueError, TypeError) as exc:
            self.get_logger().error(f"rejected parameter change {changes}: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self.config = config
        self.get_logger().info(f"parameters changed: {changes}")
        self.guarded(self.on_config, "a parameter change")(config)
        return SetParametersResult(successful=True)

    def on_config(self, config: Any) -> None:
        """Called after a valid parameter change; ``self.config`` is already ``config``."""

    def _known_types_only(self, callback: Callable, per_parameter: bool) -> Callable:
        """A parameter service's callback that rejects values of a type ParameterType does not
        define: rclpy's raises on them, and the exception ends the node's spin."""

        def checked(request, response):
            unknown = {
                id(p): f"parameter {p.name!r} has value type {p.value.type}, not a ParameterType"
                for p in request.parameters
                if p.value.type not in PARAMETER_TYPES
            }
            if not unknown:
                return callback(request, response)
            reason = "; ".join(unknown.values())
            self.get_logger().error(f"rejected parameter change: {reason}")
            if not per_parameter:  # atomically: all or none
                response.result = SetParametersResult(successful=False, reason=reason)
                return response
            known = [p for p in request.parameters if id(p) not in unknown]
            results = iter(callback(type(request)(parameters=known), type(response)()).results)
            response.results = [
                SetParametersResult(successful=False, reason=unknown[id(p)])
                if id(p) in unknown
                else next(results)
                for p in request.parameters
            ]
            return response

        return checked


def _ros_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return value


def _descriptor(spec: Any) -> ParameterDescriptor:
    desc = ParameterDescriptor(description=spec.doc)
    if spec.choices:
        desc.additional_constraints = f"one of {list(spec.choices)}"
    elif isinstance(spec.default, bool) or spec.low is None or spec.high is None:
        pass
    elif isinstance(spec.default, int):
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    elif isinstance(spec.default, float):
        desc.floating_point_range = [
            FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))
        ]
    return desc


class Diagnostics:
    """Publishes one DiagnosticStatus for its node on /diagnostics and logs problems, throttled.

    ``report(level, message, **values)`` publishes the status with every counter and value;
    counters of errors and warnings accumulate for the life of the node.
    """

    def __init__(self, node: Node) -> None:
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.counts: dict[str, int] = {}

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def report(self, level: bytes, message: str, **values: Any) -> None:
        logger = self._node.get_logger()
        if level == ERROR:
            self.count("errors")
            logger.error(message, throttle_duration_sec=1.0)
        elif level == WARN:
            self.count("warnings")
            logger.warning(message, throttle_duration_sec=1.0)
        status = DiagnosticStatus(
            level=level,
            name=self._node.get_fully_qualified_name(),
            message=message,
            hardware_id="loadshare_ros",
        )
        items = {**{f"count.{k}": v for k, v in self.counts.items()}, **values}
        status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in items.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(array)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def idle_once_started() -> None:
    """With ``IDLE_ENV`` set, put the thread that runs the callbacks under SCHED_IDLE (allowed
    without privileges). Once the node is built: a node started idle waits for a free core
    through its imports and discovery, seconds long while the perception nodes keep the cores
    busy (a respawn mid-lift). That thread only: the middleware's threads stay ordinary, so that
    a late subscriber gets this node's latched outputs without waiting for a free core."""
    if os.environ.get(IDLE_ENV) == "1":
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """The Jazzy main: init, spin until Ctrl-C or shutdown, always clean up.

    Returns:
        The process exit code: 0, or 1 when the node could not start (invalid parameters).
    """
    die_with_parent()
    stacks_on_request()
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = node_factory()
        except (ValueError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
            # the config dataclass, or rclpy's range check, rejected the start-up parameters
            print(f"[FATAL] invalid parameters: {exc}", file=sys.stderr)
            return 1
        idle_once_started()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if rclpy.ok():
            raise
        # SIGINT shut the context down while the executor took a message, whose conversion failed
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
