"""`study-app robot check`: connect with the configured robot adapter, list the topics it sees and
say what is missing, so that a lab can set the robot up before the first participant comes.

- ros2: a read-only node of its own (`<node_name>_check`, no endpoints: it publishes nothing, so it
  can run beside a running server) joins the graph with the server's settings, waits until discovery
  has settled, lists every topic with its types and publisher/subscriber counts, and checks that
  something subscribes to the velocity topic (required) and to the head topic, and that something
  publishes odometry and joint states (optional: without them the console shows a dead-reckoned
  pose), each with a message type and QoS that match the app's.
- rosbridge: connects to the WebSocket and asks rosapi (started by rosbridge's launch file) for
  the topics and for the nodes subscribing to the velocity and head topics and publishing
  odometry, leaving out rosbridge's own nodes (whose endpoints are the app's, not the robot's).
- simulated, log_only: nothing to connect to.

The command itself (its arguments, printing and exit status: 0 ready, 1 something missing, 2 the
check could not run) is `study_app.cli.robot`.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from study_app.robot.factory import robot_options


class Verdict(StrEnum):
    OK = "ok"
    MISSING = "missing"  # a required item: the robot will not move without it
    WARNING = "warning"  # optional: the app copes, with less
    WRONG_TYPE = "wrong type"
    INCOMPATIBLE = "incompatible"  # ROS 2: the type fits, the QoS does not (DDS connects nothing)


@dataclass(frozen=True)
class Finding:
    verdict: Verdict
    topic: str
    text: str

    @property
    def blocking(self) -> bool:
        return self.verdict in (Verdict.MISSING, Verdict.WRONG_TYPE, Verdict.INCOMPATIBLE)


@dataclass(frozen=True)
class SeenTopic:
    """A topic and, where the adapter can tell, the message type of each publisher and subscriber
    endpoint of the robot's side (the checking node's own endpoints left out)."""

    name: str
    types: tuple[str, ...]
    publishers: tuple[str, ...] | None = None  # None: the adapter cannot tell
    subscribers: tuple[str, ...] | None = None


@dataclass
class CheckReport:
    adapter: str
    target: str  # what was checked: a domain and node, a URL, ...
    connected: bool = False
    topics: list[SeenTopic] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)
    note: str | None = None

    @property
    def ok(self) -> bool:
        return self.connected and not any(f.blocking for f in self.findings)

    def lines(self) -> list[str]:
        out = [f"robot adapter: {self.adapter} ({self.target})"]
        if self.note:
            out.append(self.note)
        if self.topics:
            out.append(f"topics seen ({len(self.topics)}):")
            for topic in sorted(self.topics, key=lambda t: t.name):
                counts = ""
                if topic.publishers is not None and topic.subscribers is not None:
                    counts = f"  [{len(topic.publishers)} pub, {len(topic.subscribers)} sub]"
                out.append(f"  {topic.name}  {', '.join(topic.types) or '?'}{counts}")
        for finding in self.findings:
            out.append(f"{finding.verdict.value.upper():>10}  {finding.topic}: {finding.text}")
        out.append("result: ready" if self.ok else "result: NOT ready (see above)")
        return out


def _normalise_type(ros_type: str) -> str:
    """`pkg/Type` -> `pkg/msg/Type`, the spelling ROS 2's graph uses."""
    parts = ros_type.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else ros_type


def _judge(
    seen: dict[str, SeenTopic],
    topic: str,
    expected_type: str,
    *,
    need: str,
    required: bool,
    purpose: str,
    hint: str = "",
) -> Finding:
    """Is there a `need` ("subscriber": someone listens to what the app publishes, or "publisher")
    of the expected type on `topic`?"""
    expected = _normalise_type(expected_type)
    info = seen.get(topic)
    absent = Verdict.MISSING if required else Verdict.WARNING
    if info is None:
        return Finding(absent, topic, f"no such topic: {purpose}")
    endpoints = info.subscribers if need == "subscriber" else info.publishers
    if endpoints is None:  # the adapter cannot see endpoints: judge by the topic's type alone
        endpoints = info.types
    matching = [t for t in endpoints if _normalise_type(t) == expected]
    if matching:
        plural = "s" if len(matching) != 1 else ""
        return Finding(Verdict.OK, topic, f"{len(matching)} {need}{plural} of {expected}")
    if endpoints:
        text = f"the robot's {need}s use {', '.join(sorted(set(endpoints)))}, the app {expected}"
        return Finding(Verdict.WRONG_TYPE, topic, text + (f"; {hint}" if hint else ""))
    return Finding(absent, topic, f"no {need}: {purpose}")


# ---------------------------------------------------------------------------------------------- ROS 2


# How long the graph must stay unchanged before the check trusts what it has found, and the longest
# it waits while nothing subscribes to the velocity topic yet: when a new participant's first
# discovery exchange goes unanswered (2 of 12 runs here), the robot is found only at its next
# participant announcement, which Fast DDS sends every 3 s (found after 3.1 s and 2.7 s then).
ROS2_SETTLE_S = 0.75
ROS2_DISCOVERY_DEADLINE_S = 5.0
_ROS2_POLL_S = 0.1


async def _wait_for_discovery(graph: Any, velocity_topic: str, *, min_s: float) -> float:
    """Wait until the graph has stopped changing for ROS2_SETTLE_S, at least `min_s` has passed and
    something subscribes to the velocity topic; or until the deadline (the larger of `min_s` and
    ROS2_DISCOVERY_DEADLINE_S). Returns the seconds waited."""
    loop = asyncio.get_running_loop()
    started = loop.time()
    deadline = max(min_s, ROS2_DISCOVERY_DEADLINE_S)
    last, changed_at = graph.snapshot(), started
    while True:
        await asyncio.sleep(_ROS2_POLL_S)
        now = loop.time()
        snapshot = graph.snapshot()
        if snapshot != last:
            last, changed_at = snapshot, now
        waited = now - started
        settled = waited >= min_s and now - changed_at >= ROS2_SETTLE_S
        if waited >= deadline or (settled and graph.subscriptions(velocity_topic)):
            return waited


def _judge_ros2_qos(
    finding: Finding, endpoints: list[Any], expected_type: str, own_qos: Any, *, we_publish: bool
) -> Finding:
    """A type-wise OK finding, checked for QoS too: DDS connects nothing to an endpoint whose QoS
    is incompatible with the app's (a TRANSIENT_LOCAL velocity subscriber and the app's VOLATILE
    publisher, say), so that endpoint counts for nothing. Blocking when no endpoint matches."""
    from study_app.robot.ros2 import explain_unmatched, qos_mismatches

    if finding.verdict is not Verdict.OK:
        return finding
    typed = [e for e in endpoints if e.topic_type == expected_type]
    matching = [
        e
        for e in typed
        if not (
            qos_mismatches(own_qos, e.qos_profile) if we_publish else qos_mismatches(e.qos_profile, own_qos)
        )
    ]
    unmatched = explain_unmatched(typed, expected_type, own_qos, we_publish=we_publish)
    if not unmatched:
        return finding
    if not matching:
        return Finding(Verdict.INCOMPATIBLE, finding.topic, "; ".join(unmatched))
    return Finding(finding.verdict, finding.topic, f"{finding.text}; but {'; '.join(unmatched)}")


async def check_ros2(options: dict[str, Any], *, discovery_s: float) -> CheckReport:
    """Read the graph with a node of its own (`<node_name>_check`) that has no endpoints at all: it
    publishes nothing, so it can run beside a running server without touching the robot, and every
    endpoint it counts is someone else's (a running server's publisher included)."""
    # ImportError naming the extra when rclpy is missing:
    from study_app.robot.ros2 import SENSOR_QOS, VELOCITY_QOS, Ros2Config, Ros2Graph, endpoint_node

    config = Ros2Config(**options)
    domain = config.resolved_domain_id()
    app_node = f"{config.namespace}/{config.node_name}"
    graph = await asyncio.to_thread(
        Ros2Graph, node_name=f"{config.node_name}_check", namespace=config.namespace, domain_id=domain
    )
    report = CheckReport("ros2", f"domain {domain}, the app's node {app_node}")
    try:
        report.connected = True
        cmd_vel = graph.resolve(config.cmd_vel_topic)
        waited = await _wait_for_discovery(graph, cmd_vel, min_s=discovery_s)
        report.topics = [SeenTopic(t.name, t.types, t.publishers, t.subscribers) for t in graph.topics()]
        nodes = {endpoint_node(e) for t in report.topics for e in graph.publishers(t.name)}
        server = (
            f"; the app's node {app_node} is on the graph (a server running?)" if app_node in nodes else ""
        )
        report.note = (
            f"discovery: {waited:.1f} s; read-only: the check's node {graph.name} publishes nothing, "
            f"and counts include every node{server}"
        )
        seen = {t.name: t for t in report.topics}
        base = _judge(
            seen,
            cmd_vel,
            config.cmd_vel_type,
            need="subscriber",
            required=True,
            purpose="the base will not move (is the robot's velocity controller running? "
            "STUDY_APP_ROS2_CMD_VEL_TOPIC names the topic)",
            hint="set STUDY_APP_ROS2_STAMPED=" + ("false" if config.stamped else "true"),
        )
        report.findings.append(
            _judge_ros2_qos(
                base, graph.subscriptions(cmd_vel), config.cmd_vel_type, VELOCITY_QOS, we_publish=True
            )
        )
        if config.head_topic:
            head = graph.resolve(config.head_topic)
            finding = _judge(
                seen,
                head,
                config.head_type,
                need="subscriber",
                required=False,
                purpose="head commands will move nothing (STUDY_APP_ROS2_HEAD_TOPIC, _HEAD_MODE)",
                hint="set STUDY_APP_ROS2_HEAD_MODE to match",
            )
            report.findings.append(
                _judge_ros2_qos(
                    finding, graph.subscriptions(head), config.head_type, VELOCITY_QOS, we_publish=True
                )
            )
        for topic, ros_type, what in (
            (config.odom_topic, "nav_msgs/msg/Odometry", "the console shows a dead-reckoned pose"),
            (config.joint_states_topic, "sensor_msgs/msg/JointState", "the console shows the commanded head"),
        ):
            if not topic:
                continue
            resolved = graph.resolve(topic)
            finding = _judge(seen, resolved, ros_type, need="publisher", required=False, purpose=what)
            report.findings.append(
                _judge_ros2_qos(finding, graph.publishers(resolved), ros_type, SENSOR_QOS, we_publish=False)
            )
    finally:
        await asyncio.to_thread(graph.close)
    return report


# ---------------------------------------------------------------------------------------------- rosbridge


class _RosapiClient:
    """Just enough of the rosbridge protocol to call rosapi's services."""

    def __init__(self, ws: Any, timeout_s: float) -> None:
        self._ws = ws
        self._timeout_s = timeout_s
        self._ids = itertools.count(1)

    async def call(self, service: str, args: dict[str, Any] | None = None) -> dict[str, Any] | None:
        """The service's response values, or None if it failed or did not answer in time."""
        call_id = f"study-app-check:{next(self._ids)}"
        request: dict[str, Any] = {"op": "call_service", "id": call_id, "service": service}
        if args is not None:
            request["args"] = args
        await self._ws.send(json.dumps(request))
        try:
            async with asyncio.timeout(self._timeout_s):
                async for raw in self._ws:
                    with contextlib.suppress(ValueError):
                        message = json.loads(raw)
                        if message.get("op") == "service_response" and message.get("id") == call_id:
                            if message.get("result") is False:
                                return None
                            values = message.get("values")
                            return values if isinstance(values, dict) else {}
        except TimeoutError:
            return None
        return None

    @staticmethod
    def is_bridge_node(name: str) -> bool:
        """rosbridge's own nodes (`/rosbridge_websocket` in both ROS versions' launch files, also
        rosbridge_tcp and the like, and rosapi), in any namespace. Whatever they publish or subscribe
        is a rosbridge client's (this app's own advertise, say), never the robot's."""
        base = name.rstrip("/").rsplit("/", 1)[-1]
        return base.startswith("rosbridge") or base == "rosapi"

    async def nodes(self, need: str, topic: str) -> tuple[list[str], list[str]] | None:
        """The nodes publishing (`need` "publisher") or subscribing to `topic`, as rosapi names them
        (its /rosapi/publishers and /rosapi/subscribers services, on ROS 1 and ROS 2 alike): the
        robot's side, then rosbridge's own nodes. None if rosapi did not say."""
        key = "publishers" if need == "publisher" else "subscribers"
        answer = await self.call(f"/rosapi/{key}", {"topic": topic})
        names = None if answer is None else answer.get(key)
        if not isinstance(names, list):
            return None
        robot = [str(n) for n in names if not self.is_bridge_node(str(n))]
        return robot, [str(n) for n in names if self.is_bridge_node(str(n))]


async def check_rosbridge(options: dict[str, Any], *, discovery_s: float) -> CheckReport:
    from websockets.asyncio.client import connect

    from study_app.robot.rosbridge import RosbridgeConfig

    rosbridge_fields = {k: v for k, v in options.items() if k in RosbridgeConfig.__dataclass_fields__}
    config = RosbridgeConfig(**rosbridge_fields)
    report = CheckReport("rosbridge", config.url)
    try:
        async with connect(config.url, open_timeout=max(discovery_s, 0.5), close_timeout=1.0) as ws:
            report.connected = True
            rosapi = _RosapiClient(ws, timeout_s=max(discovery_s, 0.5))
            listing = await rosapi.call("/rosapi/topics")
            if listing is None:
                report.note = (
                    "connected, but rosapi did not answer: topics cannot be listed (start rosbridge with "
                    "its launch file, which starts rosapi too)"
                )
                report.findings.append(
                    Finding(
                        Verdict.WARNING, config.cmd_vel_topic, "could not check for a velocity subscriber"
                    )
                )
                return report
            names, types = listing.get("topics") or [], listing.get("types") or []
            type_of = {name: kind for name, kind in itertools.zip_longest(names, types) if name}
            # What the robot's side must do: (topic, type, need, required, what goes wrong without it).
            base_purpose = "the base will not move (is the robot's velocity controller running?)"
            wanted = [(config.cmd_vel_topic, config.resolved_cmd_vel_type, "subscriber", True, base_purpose)]
            if config.head_topic:
                head_purpose = "head commands will move nothing"
                wanted.append((config.head_topic, config.head_type, "subscriber", False, head_purpose))
            if config.odom_topic:
                odom_purpose = "the console shows a dead-reckoned pose"
                wanted.append((config.odom_topic, config.odom_type, "publisher", False, odom_purpose))
            # Real endpoint counts, never the topic's existence: on ROS 1 the app's own advertise
            # creates the topic (rosbridge's node publishes it) with nobody subscribed. rosapi names
            # the nodes; each endpoint is taken to use the topic's one listed type.
            sides: dict[tuple[str, str], tuple[list[str], list[str]] | None] = {}
            for topic in dict.fromkeys(w[0] for w in wanted):
                if topic in type_of:
                    for need in ("publisher", "subscriber"):
                        sides[topic, need] = await rosapi.nodes(need, topic)

            def robot_side(name: str, need: str) -> tuple[str, ...] | None:
                side = sides.get((name, need))
                return None if side is None else (type_of[name],) * len(side[0])

            report.topics = [
                SeenTopic(
                    name,
                    (kind,) if kind else (),
                    publishers=robot_side(name, "publisher"),
                    subscribers=robot_side(name, "subscriber"),
                )
                for name, kind in type_of.items()
            ]
            own_nodes = sorted({node for side in sides.values() if side for node in side[1]})
            report.note = "counts leave out rosbridge's own nodes" + (
                f" ({', '.join(own_nodes)})" if own_nodes else ""
            )
            seen = {t.name: t for t in report.topics}
            for topic, ros_type, need, required, purpose in wanted:
                side = sides.get((topic, need))
                if topic in seen and side is None:  # rosapi would not say: never guess from the topic
                    text = f"rosapi did not list its {need}s: cannot check ({purpose})"
                    report.findings.append(Finding(Verdict.WARNING, topic, text))
                    continue
                hint = "set the adapter's stamped option to match" if topic == config.cmd_vel_topic else ""
                finding = _judge(
                    seen, topic, ros_type, need=need, required=required, purpose=purpose, hint=hint
                )
                if side and side[0]:  # name the robot's nodes
                    finding = Finding(finding.verdict, topic, f"{finding.text} ({', '.join(side[0])})")
                elif side and side[1]:  # say why a topic with endpoints has none that count
                    own = ", ".join(side[1])
                    text = f"{finding.text}; the only {need} is rosbridge's own {own}, not the robot"
                    finding = Finding(finding.verdict, topic, text)
                report.findings.append(finding)
    except (OSError, TimeoutError) as exc:
        report.note = f"cannot connect to rosbridge at {config.url}: {exc}"
    except Exception as exc:  # websockets' handshake errors and the like: report, do not crash the CLI
        report.note = f"cannot talk to rosbridge at {config.url}: {type(exc).__name__}: {exc}"
    return report


# ---------------------------------------------------------------------------------------------- entry point


async def check_robot(settings: Any, *, discovery_s: float = 2.0) -> CheckReport:
    """Check the robot the settings configure. Raises ImportError (naming the extra) when the
    adapter's packages are missing, ValueError on a bad setting."""
    if discovery_s <= 0:
        raise ValueError(f"discovery time must be positive, got {discovery_s}")
    kind, options = robot_options(settings)
    options.pop("max_command_age_s", None)
    if kind == "ros2":
        return await check_ros2(options, discovery_s=discovery_s)
    if kind == "rosbridge":
        return await check_rosbridge(options, discovery_s=discovery_s)
    report = CheckReport(kind, "no robot to connect to", connected=True)
    report.note = f"the {kind} adapter moves no real robot: nothing to check"
    return report
