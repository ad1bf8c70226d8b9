"""A real ROS 2 robot, joined directly: the app's own rclpy node on the robot's DDS graph.

Needs the `ros2` extra (PyPI's ROS 2 wheels: rclpy, the message packages, Fast DDS). No bridge
process runs on the robot; the node is visible to `ros2 node list` as `<namespace>/<node_name>`.

Safety rules (the same as RosbridgeRobot's; tests/robot/test_ros2_robot.py checks them on a real graph):
- A base motion is streamed as `geometry_msgs/Twist` (or `TwistStamped`, stamped with the node's
  clock) at `publish_rate_hz` for the motion's duration (distance / speed, open loop), then ended
  with one zero message. Velocity QoS: reliable, keep-last depth 1, volatile (only the latest
  velocity matters; a late joiner must not replay an old one).
- `stop()` cancels the stream and publishes zero at once; repeating it publishes zero again.
- A command older than `max_command_age_s` on arrival is dropped (the shared stale gate).
- `on_client_lost()` (the wizard's socket closed) is a stop.
- If the robot's velocity subscriber goes away, the running base command fails; when a subscriber
  matches again, the first thing it hears is a zero. With `require_subscriber` (the default) a
  command fails at once while nobody listens, rather than "completing" on a robot that heard nothing.
- A robot that dies without leaving the graph (killed, powered off, unplugged) stays "matched" until
  its participant lease runs out, which is the robot's setting (Fast DDS: 20 s). So the adapter also
  watches the acknowledgements of its reliable velocity publisher (`AckWatch`): a velocity message
  still unacknowledged `ack_timeout_s` (0.5 s) after it was sent ends the stream like a lost
  subscriber, and `connected` is false until the robot acknowledges again.
- `close()` publishes zero, waits (briefly) until the robot acknowledged it, then destroys the node.

Threads: rclpy spins in its own thread (a single-threaded executor), never on the web server's
event loop. Subscription callbacks (odometry, joint states, publisher matches) copy the numbers they
need and hand them to the loop with `loop.call_soon_threadsafe`; all adapter state is touched on the
loop only. Publishing is done from the loop thread (rcl publishers are thread-safe). Acknowledgements
are polled from the loop with a zero timeout: rclpy's `wait_for_all_acked` keeps the GIL while it
waits, so a blocking wait, even in another thread, would stall the whole process.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Literal

try:
    import rclpy
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.duration import Duration, Infinite
    from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.publisher import Publisher
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
        qos_policy_name_from_kind,
    )
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
except ImportError as exc:  # pragma: no cover - exercised by the test that hides rclpy
    raise ImportError(
        "the ROS 2 robot adapter needs rclpy and the ROS 2 message packages, which come with the "
        "'ros2' extra: pip install -e '.[ros2]' (or choose STUDY_APP_ROBOT_ADAPTER=rosbridge). "
        f"Import failed: {exc}"
    ) from exc

from study_app.robot.base import BASE_KINDS, HEAD_KINDS, CommandStatus
from study_app.robot.commands import CommandKind
from study_app.robot.streaming import LinkDown, StreamingRobotAdapter

log = logging.getLogger(__name__)

HeadMode = Literal["trajectory", "array"]
HEAD_MODES: tuple[str, ...] = ("trajectory", "array")
# ROS_DOMAIN_ID's valid range with Fast DDS's default port mapping.
MAX_DOMAIN_ID = 232
# How often AckWatch is fed while something awaits acknowledgement (each poll costs ~0.1 ms), and
# while the robot is lost (to see it back).
ACK_POLL_S = 0.02
ACK_POLL_LOST_S = 0.1

# Velocity commands: every message must arrive (reliable), only the latest counts (depth 1), and a
# subscriber that joins late must not be handed an old velocity (volatile).
# Depth 1 also makes the robot acknowledge every message at once, which AckWatch relies on: Fast DDS
# piggybacks a heartbeat (which a reliable reader must answer) on a message only when the writer's
# history is full, which with depth 1 is after every message. With depth 2 or more the robot would
# acknowledge only on the periodic heartbeat, every 3 s (measured with Fast DDS 3.2: ~6 ms vs 3.0 s).
VELOCITY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Odometry and joint states: best effort matches both reliable and best-effort publishers.
SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)


class Ros2Unavailable(LinkDown):
    """The node is not running (not started, or closed)."""


@dataclass(frozen=True)
class Ros2Config:
    node_name: str = "study_app"
    namespace: str = ""  # e.g. "/lab1": relative topic names below resolve under it
    domain_id: int | None = None  # None: ROS_DOMAIN_ID from the environment, else 0
    cmd_vel_topic: str = "/cmd_vel"
    # ROS 2 Jazzy's diff_drive_controller subscribes to TwistStamped on ~/cmd_vel.
    stamped: bool = False
    frame_id: str = "base_link"
    publish_rate_hz: float = 20.0
    head_topic: str | None = "/head_controller/joint_trajectory"  # None: a robot without a head
    head_mode: HeadMode = "trajectory"  # JointTrajectory, or Float64MultiArray (forward_command_controller)
    head_joint_names: tuple[str, str] = ("head_pan_joint", "head_tilt_joint")
    # Signs from this app's convention (pan left +, tilt up +) to the robot's joints.
    head_pan_sign: float = 1.0
    head_tilt_sign: float = 1.0
    pan_limits_rad: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    tilt_limits_rad: tuple[float, float] = (-0.5, 0.6)
    max_head_speed_radps: float = 1.5
    max_linear_speed_mps: float = 0.5
    max_angular_speed_radps: float = 1.5
    # Read back when something publishes them; until then the pose is dead-reckoned from what was sent.
    odom_topic: str | None = "/odom"
    joint_states_topic: str | None = "/joint_states"
    # Fail commands while nothing subscribes to cmd_vel (the robot's controller is not up).
    require_subscriber: bool = True
    # start() waits this long for the robot's velocity subscriber to be discovered.
    connect_timeout_s: float = 3.0
    # close() waits this long for the robot to acknowledge the final zero.
    zero_ack_timeout_s: float = 0.5
    # A velocity message the robot has not acknowledged this long after it was sent means the robot
    # stopped listening (killed, powered off, out of Wi-Fi range) though it is still on the graph:
    # the stream stops. A live robot acknowledges in milliseconds (see AckWatch).
    ack_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        if (
            not self.node_name
            or not self.node_name.replace("_", "a").isalnum()
            or self.node_name[0].isdigit()
        ):
            raise ValueError(
                f"node_name {self.node_name!r} must be letters, digits and underscores, not starting with a digit"
            )
        if self.namespace and not self.namespace.startswith("/"):
            raise ValueError(f"namespace {self.namespace!r} must start with / (or be empty)")
        if self.domain_id is not None and not 0 <= self.domain_id <= MAX_DOMAIN_ID:
            raise ValueError(f"domain_id must lie in 0..{MAX_DOMAIN_ID}, got {self.domain_id}")
        if self.head_mode not in HEAD_MODES:
            raise ValueError(
                f"head_mode {self.head_mode!r} is not supported; use one of {', '.join(HEAD_MODES)}"
            )
        if len(self.head_joint_names) != 2 or not all(self.head_joint_names):
            raise ValueError(f"head_joint_names must be (pan joint, tilt joint), got {self.head_joint_names}")
        if not self.cmd_vel_topic:
            raise ValueError("cmd_vel_topic must not be empty")
        for name in (
            "publish_rate_hz",
            "max_head_speed_radps",
            "max_linear_speed_mps",
            "max_angular_speed_radps",
            "connect_timeout_s",
            "zero_ack_timeout_s",
            "ack_timeout_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    @property
    def cmd_vel_type(self) -> str:
        return "geometry_msgs/msg/TwistStamped" if self.stamped else "geometry_msgs/msg/Twist"

    @property
    def head_type(self) -> str:
        return (
            "trajectory_msgs/msg/JointTrajectory"
            if self.head_mode == "trajectory"
            else ("std_msgs/msg/Float64MultiArray")
        )

    def resolved_domain_id(self) -> int:
        if self.domain_id is not None:
            return self.domain_id
        raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if not raw:
            return 0
        try:
            value = int(raw)
        except ValueError:
            raise ValueError(f"ROS_DOMAIN_ID={raw!r} is not a number") from None
        if not 0 <= value <= MAX_DOMAIN_ID:
            raise ValueError(f"ROS_DOMAIN_ID must lie in 0..{MAX_DOMAIN_ID}, got {value}")
        return value


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


_NO_WAIT = Duration(nanoseconds=0)


def duration_msg(seconds: float) -> Any:
    """A builtin_interfaces/Duration of `seconds` (>= 0)."""
    return Duration(nanoseconds=max(0, round(seconds * 1e9))).to_msg()


@dataclass(frozen=True)
class TopicInfo:
    """One topic of the graph as the node sees it. `publishers` and `subscribers` hold the message
    type of each endpoint of *other* nodes (this node's own endpoints are left out)."""

    name: str
    types: tuple[str, ...]
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]


# ---------------------------------------------------------------------------------------------- QoS


@dataclass(frozen=True)
class QosMismatch:
    """One QoS policy on which a subscription and a publisher cannot match (DDS then connects
    nothing: no message flows, and neither side's matched count goes up)."""

    policy: str  # "reliability", "durability", "deadline", "liveliness", "liveliness lease"
    requested: str  # what the subscription asks for
    offered: str  # what the publisher offers


def _finite_s(duration: Duration) -> float | None:
    """Seconds, or None for "not set" (0) and infinite: both mean no limit."""
    ns = duration.nanoseconds
    return None if ns <= 0 or duration == Infinite else ns / 1e9


def _policy_name(value: Any) -> str:
    return str(getattr(value, "name", value)).lower()


def qos_mismatches(offered: QoSProfile, requested: QoSProfile) -> list[QosMismatch]:
    """The request-vs-offer rules of DDS for the policies ROS 2 exposes: why a publisher with
    `offered` and a subscription with `requested` would not match. Empty when they match.

    Written out rather than rclpy's `qos_check_compatible`, which mistakes a profile's unset
    deadline (0) for a deadline when the other profile, read from the graph, says "infinite".
    History and depth are not part of it: they do not affect matching (and DDS discovery does
    not even tell them: the graph reports them as unknown)."""
    out: list[QosMismatch] = []
    if (
        requested.reliability == ReliabilityPolicy.RELIABLE
        and offered.reliability == ReliabilityPolicy.BEST_EFFORT
    ):
        out.append(QosMismatch("reliability", "reliable", "best_effort"))
    if (
        requested.durability == DurabilityPolicy.TRANSIENT_LOCAL
        and offered.durability == DurabilityPolicy.VOLATILE
    ):
        out.append(QosMismatch("durability", "transient_local", "volatile"))
    wanted, given = _finite_s(requested.deadline), _finite_s(offered.deadline)
    if wanted is not None and (given is None or given > wanted):
        out.append(QosMismatch("deadline", f"{wanted:g} s", f"{given:g} s" if given else "none"))
    if (
        requested.liveliness == LivelinessPolicy.MANUAL_BY_TOPIC
        and offered.liveliness != LivelinessPolicy.MANUAL_BY_TOPIC
    ):
        out.append(QosMismatch("liveliness", "manual_by_topic", _policy_name(offered.liveliness)))
    wanted, given = (
        _finite_s(requested.liveliness_lease_duration),
        _finite_s(offered.liveliness_lease_duration),
    )
    if wanted is not None and (given is None or given > wanted):
        out.append(QosMismatch("liveliness lease", f"{wanted:g} s", f"{given:g} s" if given else "none"))
    return out


def endpoint_node(endpoint: Any) -> str:
    """The fully qualified node name of a graph endpoint (`TopicEndpointInfo`)."""
    return f"{endpoint.node_namespace.rstrip('/')}/{endpoint.node_name}"


def explain_unmatched(
    endpoints: list[Any], expected_type: str, own_qos: QoSProfile, *, we_publish: bool
) -> list[str]:
    """For the robot's endpoints on a topic that do not match the app's (a different message type
    or QoS), one sentence each saying why and what to change."""
    out = []
    for endpoint in endpoints:
        who = endpoint_node(endpoint)
        if endpoint.topic_type != expected_type:
            out.append(f"{who} uses {endpoint.topic_type}, the app {expected_type}")
            continue
        offered, requested = (
            (own_qos, endpoint.qos_profile) if we_publish else (endpoint.qos_profile, own_qos)
        )
        for m in qos_mismatches(offered, requested):
            if we_publish:
                out.append(
                    f"incompatible QoS: {who} asks for {m.policy} {m.requested}, the app publishes "
                    f"{m.offered}; set the robot's subscriber to {m.policy} {m.offered}"
                )
            else:
                out.append(
                    f"incompatible QoS: {who} publishes {m.policy} {m.offered}, the app asks for "
                    f"{m.requested}; set the robot's publisher to {m.policy} {m.requested}"
                )
    return out


# ---------------------------------------------------------------------------------------------- graph


class _ReadOnlyNode(Node):
    """A node without a single endpoint, to read the graph and nothing else.

    rclpy's Node always creates a /parameter_events publisher and publishes on it while declaring
    `use_sim_time`; refusing that one publisher (rclpy treats a missing one as "none") leaves a node
    that cannot publish at all. The type description service is switched off by its parameter."""

    def create_publisher(self, *args: Any, **kwargs: Any) -> Any:
        topic = args[1] if len(args) > 1 else kwargs.get("topic")
        if topic == "/parameter_events":
            return None
        raise RuntimeError("the graph reader publishes nothing")


class Ros2Graph:
    """A read-only look at a ROS 2 graph (for `study-app robot check`): its own context and a node
    with no publishers, subscriptions or services, so that it can run beside a running server
    without touching the robot. No executor: graph queries read rmw's graph cache directly."""

    def __init__(self, *, node_name: str, namespace: str = "", domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.node = _ReadOnlyNode(
                node_name,
                namespace=namespace or None,
                context=self.context,
                start_parameter_services=False,
                use_global_arguments=False,
                enable_rosout=False,
                parameter_overrides=[Parameter("start_type_description_service", value=False)],
            )
        except Exception:
            self.context.try_shutdown()
            raise

    @property
    def name(self) -> str:
        return str(self.node.get_fully_qualified_name())

    def resolve(self, topic: str) -> str:
        return str(self.node.resolve_topic_name(topic))

    def snapshot(self) -> tuple[Any, ...]:
        """What discovery has found so far, to tell when it stops changing: nodes, topics and
        their types, and the endpoints on each topic."""
        nodes = tuple(sorted(self.node.get_node_names_and_namespaces()))
        topics = tuple(
            (name, tuple(types), self.node.count_publishers(name), self.node.count_subscribers(name))
            for name, types in sorted(self.node.get_topic_names_and_types())
        )
        return nodes, topics

    def topics(self) -> list[TopicInfo]:
        """Every topic with the types of its endpoints (this node has none to leave out)."""
        return [
            TopicInfo(
                name,
                tuple(types),
                tuple(e.topic_type for e in self.node.get_publishers_info_by_topic(name)),
                tuple(e.topic_type for e in self.node.get_subscriptions_info_by_topic(name)),
            )
            for name, types in self.node.get_topic_names_and_types()
        ]

    def publishers(self, topic: str) -> list[Any]:
        return list(self.node.get_publishers_info_by_topic(topic))

    def subscriptions(self, topic: str) -> list[Any]:
        return list(self.node.get_subscriptions_info_by_topic(topic))

    def close(self) -> None:
        self.node.destroy_node()
        self.context.try_shutdown()


# ---------------------------------------------------------------------------------------------- liveliness


class AckWatch:
    """Is the robot still acknowledging the velocity messages? Pure bookkeeping on the loop's clock;
    the adapter feeds it each publish and each poll of `wait_for_all_acked` (zero timeout).

    A live robot acknowledges each message within milliseconds (Fast DDS, depth 1: the heartbeat
    rides on the message; measured ~6 ms, and at worst 0.18 s on a 2-core machine with both cores
    busy). A killed one never does. So: time during which something published stays unacknowledged
    is added up, poll by poll, and once it reaches `timeout_s` the robot is lost. Only time between
    polls that came on schedule counts (each gap at most `max_step_s`): if the app's own loop stalls,
    the robot's acknowledgement may well have come meanwhile, so the stall is not held against it.
    One poll that finds everything acknowledged clears it all, and ends a loss."""

    def __init__(self, timeout_s: float, *, max_step_s: float = 0.1) -> None:
        self.timeout_s = timeout_s
        self.max_step_s = max_step_s
        self.pending = False  # something was published that no poll has seen acknowledged yet
        self.lost = False
        self.unacked_s = 0.0
        self._since = 0.0

    @property
    def watching(self) -> bool:
        """Polls are needed: something awaits acknowledgement, or the robot is lost (to see it back)."""
        return self.pending or self.lost

    def published(self, now: float) -> None:
        if not self.pending:
            self.pending = True
            self._since = now

    def observe(self, all_acked: bool, now: float) -> Literal["lost", "back"] | None:
        """One poll's answer; returns "lost" or "back" when that changes."""
        if all_acked:
            self.pending = False
            self.unacked_s = 0.0
            if self.lost:
                self.lost = False
                return "back"
            return None
        if not self.pending:  # unacknowledged without a publish we noted: count from now
            self.published(now)
        self.unacked_s += min(max(0.0, now - self._since), self.max_step_s)
        self._since = now
        if not self.lost and self.unacked_s >= self.timeout_s:
            self.lost = True
            return "lost"
        return None

    def reset(self) -> None:
        """Nobody subscribes any more: nothing is owed."""
        self.pending = self.lost = False
        self.unacked_s = 0.0


class _Ros2Node:
    """The rclpy side: context, node, publishers, subscriptions and the executor thread.

    Callbacks run on the executor thread and only forward plain values to the adapter's loop.
    """

    def __init__(self, config: Ros2Config, robot: Ros2Robot, loop: asyncio.AbstractEventLoop) -> None:
        self.config = config
        self._robot = robot
        self._loop = loop
        self.context = Context()
        # No signal handlers: the web server owns SIGINT/SIGTERM, and this may run off the main thread.
        rclpy.init(
            context=self.context,
            domain_id=config.resolved_domain_id(),
            signal_handler_options=SignalHandlerOptions.NO,
        )
        try:
            self.node = Node(
                config.node_name,
                namespace=config.namespace or None,
                context=self.context,
                start_parameter_services=False,
                use_global_arguments=False,
            )
            self.cmd_vel: Publisher[Any] = self.node.create_publisher(
                TwistStamped if config.stamped else Twist,
                config.cmd_vel_topic,
                VELOCITY_QOS,
                event_callbacks=PublisherEventCallbacks(
                    matched=self._on_matched, incompatible_qos=self._incompatible(config.cmd_vel_topic)
                ),
            )
            self.head: Publisher[Any] | None = None
            if config.head_topic:
                head_type = JointTrajectory if config.head_mode == "trajectory" else Float64MultiArray
                self.head = self.node.create_publisher(
                    head_type,
                    config.head_topic,
                    VELOCITY_QOS,
                    event_callbacks=PublisherEventCallbacks(
                        incompatible_qos=self._incompatible(config.head_topic)
                    ),
                )
            if config.odom_topic:
                self.node.create_subscription(Odometry, config.odom_topic, self._on_odometry, SENSOR_QOS)
            if config.joint_states_topic and config.head_topic:
                self.node.create_subscription(
                    JointState, config.joint_states_topic, self._on_joint_state, SENSOR_QOS
                )
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except Exception:
            self.context.try_shutdown()
            raise
        self._stopping = threading.Event()
        self.thread = threading.Thread(target=self._spin, name=f"rclpy-{config.node_name}", daemon=True)
        self.thread.start()

    @property
    def resolved_cmd_vel_topic(self) -> str:
        return self.cmd_vel.topic_name

    def _spin(self) -> None:
        # spin_once in a loop rather than spin(): a callback that raises (a malformed message) is
        # logged and the node keeps listening, instead of the thread dying silently.
        while not self._stopping.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                return
            except Exception:
                if self._stopping.is_set():
                    return
                log.exception("ros2: a callback failed; the node carries on")

    def _hand_over(self, callback: Any, *args: Any) -> None:
        with contextlib.suppress(RuntimeError):  # the loop closed while rclpy was delivering
            self._loop.call_soon_threadsafe(callback, *args)

    # ---- executor thread

    def _on_matched(self, info: QoSPublisherMatchedInfo) -> None:
        self._hand_over(self._robot._on_subscribers_changed, int(info.current_count))

    @staticmethod
    def _incompatible(topic: str) -> Any:
        # In the app's log (rclpy's default handler writes to ROS's own log only).
        def warn(info: Any) -> None:
            log.warning(
                "ros2: a subscriber on %s asks for QoS the app's publisher does not offer (%s): it "
                "will hear nothing; `study-app robot check` says what to change",
                topic,
                qos_policy_name_from_kind(info.last_policy_kind).lower(),
            )

        return warn

    def _on_odometry(self, msg: Odometry) -> None:
        pose, twist = msg.pose.pose, msg.twist.twist
        q = pose.orientation
        values = (
            float(pose.position.x),
            float(pose.position.y),
            yaw_from_quaternion(q.x, q.y, q.z, q.w),
            float(twist.linear.x),
            float(twist.angular.z),
        )
        if all(math.isfinite(v) for v in values):
            self._hand_over(self._robot._apply_odometry, *values)

    def _on_joint_state(self, msg: JointState) -> None:
        positions = dict(zip(msg.name, msg.position, strict=False))
        pan_joint, tilt_joint = self.config.head_joint_names
        if pan_joint in positions and tilt_joint in positions:
            pan = self.config.head_pan_sign * float(positions[pan_joint])
            tilt = self.config.head_tilt_sign * float(positions[tilt_joint])
            self._hand_over(self._robot._apply_joint_state, pan, tilt)

    # ---- loop thread

    def publish_twist(self, linear: float, angular: float) -> None:
        twist = Twist()
        twist.linear.x = float(linear)
        twist.angular.z = float(angular)
        if not self.config.stamped:
            self.cmd_vel.publish(twist)
            return
        stamped = TwistStamped()
        stamped.header.stamp = self.node.get_clock().now().to_msg()
        stamped.header.frame_id = self.config.frame_id
        stamped.twist = twist
        self.cmd_vel.publish(stamped)

    def publish_head(self, pan: float, tilt: float, duration_s: float) -> None:
        assert self.head is not None
        positions = [self.config.head_pan_sign * pan, self.config.head_tilt_sign * tilt]
        if self.config.head_mode == "array":
            self.head.publish(Float64MultiArray(data=positions))
            return
        # A zero header stamp means "start now" to joint_trajectory_controller.
        point = JointTrajectoryPoint(positions=positions, time_from_start=duration_msg(duration_s))
        self.head.publish(JointTrajectory(joint_names=list(self.config.head_joint_names), points=[point]))

    def subscriber_count(self) -> int:
        return self.cmd_vel.get_subscription_count()

    def all_acked(self) -> bool:
        """Has every matched reliable subscriber acknowledged everything published on cmd_vel?
        A poll: rclpy keeps the GIL while `wait_for_all_acked` waits, so never wait here.
        (True with no subscriber; best-effort subscribers owe no acknowledgement.)"""
        return bool(self.cmd_vel.wait_for_all_acked(_NO_WAIT))

    def unmatched_cmd_vel_subscribers(self) -> list[str]:
        """Why the robot's subscriptions on cmd_vel (on the graph, not matched) do not match."""
        topic = self.resolved_cmd_vel_topic
        me = (self.node.get_name(), self.node.get_namespace())
        others = [
            e
            for e in self.node.get_subscriptions_info_by_topic(topic)
            if (e.node_name, e.node_namespace) != me
        ]
        return explain_unmatched(others, self.config.cmd_vel_type, VELOCITY_QOS, we_publish=True)

    # ---- any thread (blocking: call through asyncio.to_thread)

    def topics(self) -> list[TopicInfo]:
        me = (self.node.get_name(), self.node.get_namespace())

        def others(endpoints: list[Any]) -> tuple[str, ...]:
            return tuple(e.topic_type for e in endpoints if (e.node_name, e.node_namespace) != me)

        return [
            TopicInfo(
                name,
                tuple(types),
                others(self.node.get_publishers_info_by_topic(name)),
                others(self.node.get_subscriptions_info_by_topic(name)),
            )
            for name, types in self.node.get_topic_names_and_types()
        ]

    def destroy(self) -> None:
        self._stopping.set()
        self.thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()


class Ros2Robot(StreamingRobotAdapter):
    kind = "ros2"
    config: Ros2Config

    def __init__(
        self,
        config: Ros2Config | None = None,
        *,
        max_command_age_s: float = 1.0,
        state_rate_hz: float = 20.0,
        **options: Any,
    ) -> None:
        """`options` are Ros2Config fields (cmd_vel_topic=..., stamped=True, ...), for the factory."""
        super().__init__(max_command_age_s=max_command_age_s, state_rate_hz=state_rate_hz)
        if config is not None and options:
            raise ValueError("give a Ros2Config or its fields as options, not both")
        for key in ("head_joint_names", "pan_limits_rad", "tilt_limits_rad"):
            if isinstance(options.get(key), list):
                options[key] = tuple(options[key])
        self.config = config or Ros2Config(**options)
        self._ros: _Ros2Node | None = None
        self._cmd_vel_subscribers = 0  # matched subscribers of cmd_vel
        self._matched = asyncio.Event()
        self.odometry_count = 0  # odometry messages applied (tests and diagnostics)
        self.joint_state_count = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._flush_handle: asyncio.TimerHandle | None = None
        self._acks = AckWatch(self.config.ack_timeout_s)
        self._ack_poll: asyncio.TimerHandle | None = None

    # ------------------------------------------------------------ lifecycle

    @property
    def running(self) -> bool:
        return self._ros is not None

    @property
    def connected(self) -> bool:
        """The node runs, the robot's velocity subscriber is matched, and it acknowledges what it is sent."""
        return self._ros is not None and self._cmd_vel_subscribers > 0 and not self._acks.lost

    @property
    def acknowledging(self) -> bool:
        """False while the robot leaves velocity messages unacknowledged (see AckWatch)."""
        return not self._acks.lost

    @property
    def head_connected(self) -> bool:
        """The node runs and something subscribes to the head topic."""
        return (
            self._ros is not None
            and self._ros.head is not None
            and self._ros.head.get_subscription_count() > 0
        )

    @property
    def has_odometry(self) -> bool:
        """Odometry has arrived; until then the pose is dead-reckoned from what was sent."""
        return self.odometry_count > 0

    @property
    def cmd_vel_topic(self) -> str:
        """The fully resolved velocity topic (namespace applied)."""
        if self._ros is not None:
            return self._ros.resolved_cmd_vel_topic
        return self.config.cmd_vel_topic

    def resolve_topic_name(self, topic: str) -> str:
        """A topic name as the node resolves it (namespace applied); the name as given before start()."""
        if self._ros is not None:
            return str(self._ros.node.resolve_topic_name(topic))
        return topic

    async def start(self) -> None:
        """Join the graph; wait up to connect_timeout_s for the robot's velocity subscriber (the
        console shows `connected: false` until one matches)."""
        if self._ros is not None:
            return
        loop = self._loop = asyncio.get_running_loop()
        # Creating the DDS participant takes tens of milliseconds: keep it off the loop.
        self._ros = await asyncio.to_thread(_Ros2Node, self.config, self, loop)
        self._on_subscribers_changed(self._ros.subscriber_count())
        log.info(
            "ros2: node %s joined domain %d; publishing %s on %s",
            self._ros.node.get_fully_qualified_name(),
            self.config.resolved_domain_id(),
            self.config.cmd_vel_type,
            self.cmd_vel_topic,
        )
        if not await self.wait_connected(self.config.connect_timeout_s):
            unmatched = self._ros.unmatched_cmd_vel_subscribers()
            if unmatched:
                log.warning(
                    "ros2: nothing that subscribes to %s matches: %s",
                    self.cmd_vel_topic,
                    "; ".join(unmatched),
                )
            else:
                log.warning(
                    "ros2: nothing subscribes to %s yet; is the robot's controller running?",
                    self.cmd_vel_topic,
                )

    async def wait_connected(self, timeout_s: float) -> bool:
        try:
            await asyncio.wait_for(self._matched.wait(), timeout_s)
        except TimeoutError:
            return False
        return True

    async def close(self) -> None:
        """Send zero, give the robot a moment to acknowledge it, then destroy the node."""
        if self._ros is None:
            return
        await self.stop()
        ros, self._ros = self._ros, None
        if self._ack_poll is not None:
            self._ack_poll.cancel()
            self._ack_poll = None
        # A robot that is not acknowledging anyway (lost) would only delay the shutdown.
        if (
            self._cmd_vel_subscribers > 0
            and not self._acks.lost
            and not await self._wait_all_acked(ros, self.config.zero_ack_timeout_s)
        ):
            log.warning(
                "ros2: the robot did not acknowledge the final zero within %ss",
                self.config.zero_ack_timeout_s,
            )
        await asyncio.to_thread(ros.destroy)
        if self._flush_handle is not None:
            self._flush_handle.cancel()
            self._flush_handle = None
        self._cmd_vel_subscribers = 0
        self._acks.reset()
        self._matched.clear()
        self._notify(force=True)

    @staticmethod
    async def _wait_all_acked(ros: _Ros2Node, timeout_s: float) -> bool:
        # Polled, not `wait_for_all_acked(timeout)` in a thread: that keeps the GIL while it waits.
        deadline = time.monotonic() + timeout_s
        while not ros.all_acked():
            if time.monotonic() >= deadline:
                return False
            await asyncio.sleep(0.005)
        return True

    async def topics(self, discovery_wait_s: float = 0.0) -> list[TopicInfo]:
        """The topics this node sees on the graph, after waiting `discovery_wait_s` for discovery."""
        if self._ros is None:
            raise Ros2Unavailable("the ROS 2 node is not running: call start() first")
        if discovery_wait_s > 0:
            await asyncio.sleep(discovery_wait_s)
        return await asyncio.to_thread(self._ros.topics)

    # ------------------------------------------------------------ from the executor thread (via the loop)

    def _on_subscribers_changed(self, count: int) -> None:
        if self._ros is None:  # starting (start() reads the count itself) or closing: not news
            return
        was_connected = self.connected
        was_matched = self._cmd_vel_subscribers > 0
        self._cmd_vel_subscribers = max(0, count)
        if self._cmd_vel_subscribers > 0:
            self._matched.set()
            if self._zero_pending and self._motion is None:
                # The robot lost us earlier: whatever it last heard, it now hears zero first. (A
                # robot that was killed may still be matched beside the new one until its lease
                # ends; until then nothing is all-acknowledged, and the adapter stays unconnected.)
                self._send_twist(0.0, 0.0)
                self._zero_pending = False
        else:
            self._matched.clear()
            self._acks.reset()  # nobody left to acknowledge anything
            if was_matched:
                log.warning("ros2: the robot stopped listening on %s", self.cmd_vel_topic)
                self._zero_pending = True
                self._fail_running_motion(f"the robot stopped listening on {self.cmd_vel_topic}")
        if was_connected != self.connected:
            self._notify(force=True)

    # ------------------------------------------------------------ acknowledgements (on the loop)

    def _send_twist(self, linear: float, angular: float) -> None:
        """Every cmd_vel publish goes through here, so that AckWatch sees it."""
        ros = self._ros_node()
        ros.publish_twist(linear, angular)
        if self._loop is None:
            return
        self._acks.published(self._loop.time())
        if self._ack_poll is None:
            self._ack_poll = self._loop.call_later(ACK_POLL_S, self._poll_acks)

    def _poll_acks(self) -> None:
        self._ack_poll = None
        ros, loop = self._ros, self._loop
        if ros is None or loop is None:
            return
        change = self._acks.observe(ros.all_acked(), loop.time())
        if change == "lost":
            self._on_acks_lost()
        elif change == "back":
            self._on_acks_back()
        if self._acks.watching and self._ros is not None:
            # While lost, a slower poll is enough to see the robot come back.
            delay = ACK_POLL_LOST_S if self._acks.lost else ACK_POLL_S
            self._ack_poll = loop.call_later(delay, self._poll_acks)

    def _on_acks_lost(self) -> None:
        detail = (
            f"the robot stopped acknowledging velocity messages on {self.cmd_vel_topic} "
            f"(none for {self.config.ack_timeout_s:g} s): it stopped listening, crashed or is out of reach"
        )
        log.warning("ros2: %s; the stream is stopped", detail)
        self._fail_running_motion(detail)
        # Zero now, in case the robot is alive but slow: then it stops rather than running on until
        # its own command timeout. And zero again first once it is back (or a new one matches).
        with contextlib.suppress(Ros2Unavailable):
            self._send_twist(0.0, 0.0)
        self._zero_pending = True
        self._notify(force=True)

    def _on_acks_back(self) -> None:
        log.info("ros2: the robot acknowledges on %s again", self.cmd_vel_topic)
        if self._zero_pending and self._motion is None and self._cmd_vel_subscribers > 0:
            self._send_twist(0.0, 0.0)
            self._zero_pending = False
        self._notify(force=True)

    def _fail_running_motion(self, detail: str) -> None:
        motion = self._motion
        if motion is None:
            return
        self._motion = None
        if motion.task is not None:
            motion.task.cancel()
        self._advance(motion, asyncio.get_running_loop().time())
        if motion.remaining > 1e-9:
            self._interrupted = motion
        if not self.has_odometry:
            self._v = self._w = 0.0
        self._base.finish(CommandStatus.FAILED, time.monotonic(), detail)

    def _apply_odometry(self, x: float, y: float, yaw: float, v: float, w: float) -> None:
        self._x, self._y, self._heading, self._v, self._w = x, y, yaw, v, w
        self.odometry_count += 1
        self._notify()

    def _apply_joint_state(self, pan: float, tilt: float) -> None:
        self._measured_head = (pan, tilt)
        self.joint_state_count += 1
        self._notify()

    def _notify(self, *, force: bool = False) -> None:
        """As the base class, and a state held back by the rate limit is pushed once the interval
        has passed: the last odometry message before the robot stops must reach the console too."""
        super()._notify(force=force)
        if self._notify_pending and self._flush_handle is None and self._loop is not None:
            self._flush_handle = self._loop.call_later(self._state_interval_s, self._flush_pending_state)

    def _flush_pending_state(self) -> None:
        self._flush_handle = None
        if self._notify_pending:
            super()._notify()

    # ------------------------------------------------------------ sending

    def _ros_node(self) -> _Ros2Node:
        if self._ros is None:
            raise Ros2Unavailable("the ROS 2 node is not running")
        return self._ros

    # rcl publishes without blocking: these are coroutines only to fit StreamingRobotAdapter.
    async def _publish_twist(self, linear: float, angular: float) -> None:
        self._send_twist(linear, angular)

    async def _publish_head(self, pan: float, tilt: float, duration_s: float) -> None:
        self._ros_node().publish_head(pan, tilt, duration_s)

    # ------------------------------------------------------------ protocol

    def _refusal(self, kind: CommandKind) -> str | None:
        if self._ros is None:
            return "the ROS 2 node is not running"
        if self.config.require_subscriber and kind in BASE_KINDS:
            if self._cmd_vel_subscribers == 0:
                unmatched = self._ros.unmatched_cmd_vel_subscribers()
                if unmatched:  # something listens, but DDS will not connect it to the app
                    return f"nothing that subscribes to {self.cmd_vel_topic} matches: " + "; ".join(unmatched)
                return f"nothing subscribes to {self.cmd_vel_topic}: is the robot's controller running?"
            if self._acks.lost:
                return (
                    f"the robot does not acknowledge velocity messages on {self.cmd_vel_topic}: it stopped "
                    "listening, crashed or is out of reach (commands resume once it acknowledges again)"
                )
        if kind in HEAD_KINDS and not self.config.head_topic:
            return "this robot has no head topic configured"
        return None
