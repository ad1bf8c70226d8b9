"""A real robot through rosbridge (ROS 1 or ROS 2), speaking the rosbridge v2 JSON protocol.

Protocol: https://github.com/RobotWebTools/rosbridge_suite/blob/ros2/ROSBRIDGE_PROTOCOL.md
(`advertise`, `publish`, `subscribe`, `unadvertise`), one JSON object per WebSocket text frame.

Safety rules, which tests/robot/test_rosbridge_robot.py and test_rosbridge_reconnect.py check message
by message:
- A base motion is streamed as `geometry_msgs/Twist` (or `TwistStamped`, which ROS 2 Jazzy's
  diff_drive_controller wants) at `publish_rate_hz` for the motion's duration (distance / speed,
  open loop), then ended with one zero message. Velocity controllers time out without a stream, so a
  stalled app stops the robot rather than leaving it driving.
- `stop()` cancels the stream and publishes zero at once; repeating it publishes zero again.
- A command older than `max_command_age_s` on arrival is dropped (the shared stale gate).
- If the rosbridge connection drops, the running commands fail, the adapter reconnects with
  exponential backoff, and the first thing it publishes after re-advertising is a zero. That zero
  is then repeated at `publish_rate_hz` for `reconnect_zero_s`: in ROS a new publisher's first
  messages are lost until each subscriber has matched it (ROS 1: connected to it; ROS 2: discovered
  it), so one zero sent at once may never reach the robot. A motion command started in that window
  ends it first, so no zero is ever sent between the motion's messages.
- `on_client_lost()` (the wizard's socket closed) is a stop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from dataclasses import dataclass
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, WebSocketException

from study_app.robot.base import HEAD_KINDS, CommandStatus
from study_app.robot.commands import CommandKind
from study_app.robot.streaming import TICK_TOLERANCE_S, LinkDown, Motion, StreamingRobotAdapter

log = logging.getLogger(__name__)

HEAD_TYPES = ("trajectory_msgs/JointTrajectory", "std_msgs/Float64MultiArray", "sensor_msgs/JointState")


class RosbridgeDisconnected(LinkDown):
    pass


def _short_type(ros_type: str) -> str:
    """`pkg/msg/Type` (ROS 2 spelling) -> `pkg/Type`; rosbridge accepts both."""
    parts = ros_type.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 and parts[1] == "msg" else ros_type


@dataclass(frozen=True)
class RosbridgeConfig:
    url: str = "ws://127.0.0.1:9090"
    cmd_vel_topic: str = "/cmd_vel"
    # ROS 2 Jazzy's diff_drive_controller subscribes to TwistStamped on ~/cmd_vel.
    stamped: bool = False
    cmd_vel_type: str | None = None  # None: geometry_msgs/Twist or geometry_msgs/TwistStamped
    frame_id: str = "base_link"
    ros_version: int = 2  # only changes the field names of times: 2 sec/nanosec, 1 secs/nsecs
    publish_rate_hz: float = 20.0
    head_topic: str | None = "/head_controller/joint_trajectory"
    head_type: str = "trajectory_msgs/JointTrajectory"
    head_joint_names: tuple[str, str] = ("head_pan_joint", "head_tilt_joint")
    # Signs from this app's convention (pan left +, tilt up +) to the robot's joints.
    head_pan_sign: float = 1.0
    head_tilt_sign: float = 1.0
    pan_limits_rad: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    tilt_limits_rad: tuple[float, float] = (-0.5, 0.6)
    max_head_speed_radps: float = 1.5
    max_linear_speed_mps: float = 0.5
    max_angular_speed_radps: float = 1.5
    odom_topic: str | None = None  # e.g. /odom: when set, the pose comes from odometry, not dead reckoning
    odom_type: str = "nav_msgs/Odometry"
    reconnect_initial_s: float = 0.25
    reconnect_max_s: float = 5.0
    # After a reconnect, the zero owed to the robot is repeated at publish_rate_hz for this long, so
    # that it reaches a subscriber that matches the re-advertised publisher late. 0: one zero only.
    reconnect_zero_s: float = 1.0
    connect_timeout_s: float = 3.0
    # WebSocket ping interval and timeout: a silently dead link is noticed within about twice this.
    keepalive_s: float = 2.0

    def __post_init__(self) -> None:
        if not self.url.startswith(("ws://", "wss://")):
            raise ValueError(f"rosbridge url must start with ws:// or wss://, got {self.url!r}")
        if self.ros_version not in (1, 2):
            raise ValueError(f"ros_version must be 1 or 2, got {self.ros_version}")
        if _short_type(self.head_type) not in HEAD_TYPES:
            supported = ", ".join(HEAD_TYPES)
            raise ValueError(f"head_type {self.head_type!r} is not supported; use one of {supported}")
        for name in (
            "publish_rate_hz",
            "max_head_speed_radps",
            "max_linear_speed_mps",
            "max_angular_speed_radps",
            "reconnect_initial_s",
            "reconnect_max_s",
            "connect_timeout_s",
            "keepalive_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not self.reconnect_zero_s >= 0:
            raise ValueError(f"reconnect_zero_s must be zero or positive, got {self.reconnect_zero_s}")
        if len(self.head_joint_names) != 2:
            raise ValueError(f"head_joint_names must be (pan joint, tilt joint), got {self.head_joint_names}")

    @property
    def resolved_cmd_vel_type(self) -> str:
        if self.cmd_vel_type:
            return self.cmd_vel_type
        return "geometry_msgs/TwistStamped" if self.stamped else "geometry_msgs/Twist"


def ros_time(seconds: float, ros_version: int) -> dict[str, int]:
    whole = math.floor(seconds)
    nanos = min(int(round((seconds - whole) * 1e9)), 999_999_999)
    return {"sec": whole, "nanosec": nanos} if ros_version == 2 else {"secs": whole, "nsecs": nanos}


def twist_message(
    linear: float, angular: float, config: RosbridgeConfig, now: float | None = None
) -> dict[str, Any]:
    """The `msg` of a cmd_vel publish: Twist, or TwistStamped stamped with the wall clock."""
    twist = {
        "linear": {"x": float(linear), "y": 0.0, "z": 0.0},
        "angular": {"x": 0.0, "y": 0.0, "z": float(angular)},
    }
    if not config.stamped:
        return twist
    stamp = ros_time(time.time() if now is None else now, config.ros_version)
    return {"header": {"stamp": stamp, "frame_id": config.frame_id}, "twist": twist}


def head_message(pan: float, tilt: float, duration_s: float, config: RosbridgeConfig) -> dict[str, Any]:
    """The `msg` of a head publish commanding (pan, tilt) in this app's convention."""
    positions = [config.head_pan_sign * pan, config.head_tilt_sign * tilt]
    names = list(config.head_joint_names)
    kind = _short_type(config.head_type)
    if kind == "trajectory_msgs/JointTrajectory":
        return {
            # A zero stamp means "start now" to joint_trajectory_controller.
            "header": {"stamp": ros_time(0.0, config.ros_version), "frame_id": ""},
            "joint_names": names,
            "points": [
                {
                    "positions": positions,
                    "velocities": [],
                    "accelerations": [],
                    "effort": [],
                    "time_from_start": ros_time(duration_s, config.ros_version),
                }
            ],
        }
    if kind == "std_msgs/Float64MultiArray":
        return {"layout": {"dim": [], "data_offset": 0}, "data": positions}
    return {
        "header": {"stamp": ros_time(time.time(), config.ros_version), "frame_id": ""},
        "name": names,
        "position": positions,
        "velocity": [],
        "effort": [],
    }


class RosbridgeRobot(StreamingRobotAdapter):
    kind = "rosbridge"
    config: RosbridgeConfig

    def __init__(
        self,
        config: RosbridgeConfig | None = None,
        *,
        max_command_age_s: float = 1.0,
        state_rate_hz: float = 20.0,
        **options: Any,
    ) -> None:
        """`options` are RosbridgeConfig fields (url=..., stamped=True, ...), for the factory."""
        super().__init__(max_command_age_s=max_command_age_s, state_rate_hz=state_rate_hz)
        if config is not None and options:
            raise ValueError("give a RosbridgeConfig or its fields as options, not both")
        if isinstance(options.get("head_joint_names"), list):
            options["head_joint_names"] = tuple(options["head_joint_names"])
        self.config = config or RosbridgeConfig(**options)
        self._ws: ClientConnection | None = None
        self._connected = asyncio.Event()
        self._closing = False
        self._connection_task: asyncio.Task[None] | None = None
        # The zero repeated after a reconnect (see reconnect_zero_s), and the event that ends it early.
        self._zero_task: asyncio.Task[None] | None = None
        self._zero_done = asyncio.Event()
        self.connection_count = 0  # successful connections so far (tests and diagnostics)

    # ------------------------------------------------------------ lifecycle

    @property
    def connected(self) -> bool:
        """Connected and advertised: commands can be published."""
        return self._ws is not None and self._connected.is_set()

    @property
    def zero_window_active(self) -> bool:
        """The zero owed after a reconnect is still being repeated (tests and diagnostics)."""
        return self._zero_task is not None and not self._zero_task.done()

    @property
    def has_odometry(self) -> bool:
        """Odometry is subscribed: the pose is the robot's, not dead-reckoned."""
        return bool(self.config.odom_topic)

    async def start(self) -> None:
        """Start connecting; wait up to connect_timeout_s for the first connection, then carry on
        trying in the background (the console shows `connected: false` until it succeeds)."""
        if self._connection_task is None or self._connection_task.done():
            self._closing = False
            self._connection_task = asyncio.get_running_loop().create_task(
                self._connection_loop(), name="rosbridge-connection"
            )
        try:
            await asyncio.wait_for(self._connected.wait(), self.config.connect_timeout_s)
        except TimeoutError:
            log.warning("rosbridge: no connection to %s yet; retrying in the background", self.config.url)

    async def close(self) -> None:
        await self.stop()
        self._closing = True
        await self._end_zero_window(cancel=True)
        if self._ws is not None:
            with contextlib.suppress(RosbridgeDisconnected):
                await self._send({"op": "unadvertise", "topic": self.config.cmd_vel_topic})
                if self.config.head_topic:
                    await self._send({"op": "unadvertise", "topic": self.config.head_topic})
            await self._ws.close()
        if self._connection_task is not None:
            self._connection_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._connection_task
            self._connection_task = None

    async def wait_connected(self, timeout_s: float) -> bool:
        try:
            await asyncio.wait_for(self._connected.wait(), timeout_s)
        except TimeoutError:
            return False
        return True

    async def _connection_loop(self) -> None:
        delay = self.config.reconnect_initial_s
        while not self._closing:
            try:
                async with connect(
                    self.config.url,
                    open_timeout=self.config.connect_timeout_s,
                    ping_interval=self.config.keepalive_s,
                    ping_timeout=self.config.keepalive_s,
                    close_timeout=1.0,
                ) as ws:
                    await self._on_connected(ws)
                    delay = self.config.reconnect_initial_s
                    async for raw in ws:
                        self._on_message(raw)
            except (OSError, TimeoutError, WebSocketException, RosbridgeDisconnected) as exc:
                log.warning("rosbridge: connection to %s failed or dropped: %s", self.config.url, exc)
            except Exception:  # keep trying: giving up would leave a robot unreachable for stop
                log.exception("rosbridge: unexpected error on the connection to %s", self.config.url)
            finally:
                if self._ws is not None:
                    await self._on_connection_lost()
            if self._closing:
                break
            await asyncio.sleep(delay)
            delay = min(delay * 2, self.config.reconnect_max_s)

    async def _on_connected(self, ws: ClientConnection) -> None:
        self._ws = ws
        cfg = self.config
        await self._send(
            {
                "op": "advertise",
                "id": f"advertise:{cfg.cmd_vel_topic}",
                "topic": cfg.cmd_vel_topic,
                "type": cfg.resolved_cmd_vel_type,
            }
        )
        if cfg.head_topic:
            await self._send(
                {
                    "op": "advertise",
                    "id": f"advertise:{cfg.head_topic}",
                    "topic": cfg.head_topic,
                    "type": cfg.head_type,
                }
            )
        if cfg.odom_topic:
            await self._send(
                {
                    "op": "subscribe",
                    "id": f"subscribe:{cfg.odom_topic}",
                    "topic": cfg.odom_topic,
                    "type": cfg.odom_type,
                    "throttle_rate": 50,
                }
            )
        if self._zero_pending:
            # The link dropped earlier: whatever the robot last heard, it now hears zero. The robot's
            # subscriber may not have matched the publisher just advertised yet, and would lose a
            # lone zero: repeat it for a while (a motion command ends the repeats, see _stream).
            await self._publish_twist(0.0, 0.0)
            self._zero_pending = False
            if cfg.reconnect_zero_s > 0:
                self._zero_done = asyncio.Event()
                self._zero_task = asyncio.get_running_loop().create_task(
                    self._repeat_zero(self._zero_done), name="rosbridge-reconnect-zero"
                )
        self.connection_count += 1
        self._connected.set()
        log.info("rosbridge: connected to %s", cfg.url)
        self._notify(force=True)

    async def _on_connection_lost(self) -> None:
        self._ws = None
        self._connected.clear()
        self._zero_pending = True
        await self._end_zero_window(cancel=True)
        detail = "rosbridge connection lost"
        await self._cancel_motion(CommandStatus.FAILED, detail, remember=True)
        await self._cancel_head(CommandStatus.FAILED, detail)
        self._v = self._w = 0.0
        self._notify(force=True)

    def _on_message(self, raw: str | bytes) -> None:
        try:
            message = json.loads(raw)
        except ValueError:
            log.warning("rosbridge: ignoring a frame that is not JSON: %.80r", raw)
            return
        if not isinstance(message, dict):
            return
        op = message.get("op")
        if op == "publish" and self.config.odom_topic and message.get("topic") == self.config.odom_topic:
            self._apply_odometry(message.get("msg") or {})
        elif op == "status":
            log.log(
                logging.WARNING if message.get("level") in ("error", "warning") else logging.INFO,
                "rosbridge status: %s",
                message.get("msg"),
            )

    def _apply_odometry(self, msg: dict[str, Any]) -> None:
        try:
            pose = msg["pose"]["pose"]
            q = pose["orientation"]
            twist = msg["twist"]["twist"]
            self._x, self._y = float(pose["position"]["x"]), float(pose["position"]["y"])
            self._heading = math.atan2(
                2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2)
            )
            self._v, self._w = float(twist["linear"]["x"]), float(twist["angular"]["z"])
        except (KeyError, TypeError, ValueError) as exc:
            log.warning("rosbridge: ignoring an odometry message without pose/twist: %s", exc)
            return
        self._notify()

    # ------------------------------------------------------------ the zero after a reconnect

    async def _repeat_zero(self, done: asyncio.Event) -> None:
        """Publish zero on the publish-rate grid for reconnect_zero_s after the first one (already
        sent), until `done` is set. A motion taking over sets `done` and waits for this to return
        (see _end_zero_window), so every zero is sent before the motion's first message."""
        loop = asyncio.get_running_loop()
        period = 1.0 / self.config.publish_rate_hz
        started = loop.time()
        end = started + self.config.reconnect_zero_s
        next_publish = started + period
        try:
            while next_publish <= end + TICK_TOLERANCE_S:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(done.wait(), max(0.0, next_publish - loop.time()))
                if done.is_set():
                    return
                await self._publish_twist(0.0, 0.0)
                # As the motion stream does: after a stall, skip the missed ticks rather than burst.
                missed = max(0, math.floor((loop.time() - next_publish) / period))
                next_publish += period * (missed + 1)
        except LinkDown:
            self._zero_pending = True  # the next connection owes the zero again

    async def _end_zero_window(self, *, cancel: bool) -> None:
        """Stop repeating the reconnect zero. A motion taking over waits for a send in progress to
        finish (cancelling a WebSocket send midway is unsafe); a lost link or close() cancels."""
        task = self._zero_task
        if task is None:
            return
        self._zero_task = None
        self._zero_done.set()
        if cancel:
            task.cancel()
        # asyncio.wait, not `await task`: a cancellation of the caller (a stop cancelling the motion
        # that is waiting here) must reach the caller, not be taken for the zero task's own.
        await asyncio.wait({task})
        if not task.cancelled() and (exc := task.exception()) is not None:
            log.error("rosbridge: the reconnect zero failed: %r", exc)

    async def _stream(self, motion: Motion) -> None:
        # Before the motion's first message: no zero may follow it from the reconnect window.
        await self._end_zero_window(cancel=False)
        await super()._stream(motion)

    # ------------------------------------------------------------ sending

    async def _send(self, message: dict[str, Any]) -> None:
        ws = self._ws
        if ws is None:
            raise RosbridgeDisconnected(f"not connected to rosbridge at {self.config.url}")
        try:
            await ws.send(json.dumps(message))
        except ConnectionClosed as exc:
            raise RosbridgeDisconnected(f"rosbridge connection lost: {exc}") from exc

    async def _publish_twist(self, linear: float, angular: float) -> None:
        await self._send(
            {
                "op": "publish",
                "topic": self.config.cmd_vel_topic,
                "msg": twist_message(linear, angular, self.config),
            }
        )

    async def _publish_head(self, pan: float, tilt: float, duration_s: float) -> None:
        assert self.config.head_topic is not None
        await self._send(
            {
                "op": "publish",
                "topic": self.config.head_topic,
                "msg": head_message(pan, tilt, duration_s, self.config),
            }
        )

    # ------------------------------------------------------------ protocol

    def _refusal(self, kind: CommandKind) -> str | None:
        if not self.connected:
            return f"not connected to rosbridge at {self.config.url}"
        if kind in HEAD_KINDS and not self.config.head_topic:
            return "this robot has no head topic configured"
        return None

    def _show_stopped(self) -> None:
        # At rest at once, odometry or not: the next odometry message corrects it.
        self._v = self._w = 0.0
