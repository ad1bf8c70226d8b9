"""What the two real-robot adapters (RosbridgeRobot, Ros2Robot) share: open-loop streaming.

A base motion is streamed as velocity messages at `publish_rate_hz` for the motion's duration
(distance / speed, open loop), then ended with one zero message; a head command is published as one
trajectory per waypoint. This module keeps the bookkeeping of both (the running motion, what
`continue` resumes, slowdowns, the dead-reckoned pose, head segments and limits); an adapter supplies
the transport: how to publish a twist and a head target, whether it is connected, why it would
refuse a command now, and whether the pose comes from odometry.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from abc import abstractmethod
from dataclasses import dataclass, field
from typing import Protocol

from study_app.robot.base import (
    BASE_KINDS,
    HEAD_KINDS,
    BaseRobotAdapter,
    Channel,
    CommandStatus,
    Outcome,
    RobotState,
    Stamp,
)
from study_app.robot.commands import CommandKind, RobotCommand, head_waypoints
from study_app.robot.simulated import clamp_head, integrate_pose, wrap_angle

# uvloop (what uvicorn runs) caches loop.time() to the millisecond, so a timer set for a tick can
# wake with the clock reading up to 1 ms before it: such a wake is the tick, not an early one.
TICK_TOLERANCE_S = 1.5e-3


class LinkDown(ConnectionError):
    """A publish could not reach the robot (no connection, no node). Transports raise a subclass."""


class StreamingConfig(Protocol):
    """The configuration fields the streaming logic reads (both adapters' configs have them)."""

    @property
    def publish_rate_hz(self) -> float: ...
    @property
    def head_topic(self) -> str | None: ...
    @property
    def pan_limits_rad(self) -> tuple[float, float]: ...
    @property
    def tilt_limits_rad(self) -> tuple[float, float]: ...
    @property
    def max_head_speed_radps(self) -> float: ...
    @property
    def max_linear_speed_mps(self) -> float: ...
    @property
    def max_angular_speed_radps(self) -> float: ...


@dataclass
class Motion:
    """An open-loop base motion: constant (linear, angular) until `remaining` (m or rad) is used up."""

    command: RobotCommand
    rotate: bool
    linear: float
    angular: float
    remaining: float
    last_t: float = 0.0
    changed: asyncio.Event = field(default_factory=asyncio.Event)
    task: asyncio.Task[None] | None = None

    @property
    def speed(self) -> float:
        return abs(self.angular) if self.rotate else abs(self.linear)


@dataclass
class _HeadSegment:
    start: tuple[float, float]
    target: tuple[float, float]
    t0: float
    duration: float

    def at(self, t: float) -> tuple[float, float]:
        if self.duration <= 0 or t >= self.t0 + self.duration:
            return self.target
        f = max(0.0, (t - self.t0) / self.duration)
        return (
            self.start[0] + f * (self.target[0] - self.start[0]),
            self.start[1] + f * (self.target[1] - self.start[1]),
        )


class StreamingRobotAdapter(BaseRobotAdapter):
    """A real robot driven by open-loop velocity streams and head trajectories."""

    config: StreamingConfig

    def __init__(self, *, max_command_age_s: float = 1.0, state_rate_hz: float = 20.0) -> None:
        super().__init__(max_command_age_s=max_command_age_s, state_rate_hz=state_rate_hz)
        # The link dropped while the robot may have been moving: publish zero first once it is back.
        self._zero_pending = False
        self._base = Channel("base")
        self._head = Channel("head")
        self._motion: Motion | None = None
        self._interrupted: Motion | None = None
        self._head_task: asyncio.Task[None] | None = None
        self._head_segment: _HeadSegment | None = None
        self._x = self._y = self._heading = 0.0
        self._v = self._w = 0.0
        self._pan = self._tilt = 0.0  # the commanded head pose
        self._measured_head: tuple[float, float] | None = None  # from the robot's joint states, if read

    # ------------------------------------------------------------ the transport

    @property
    @abstractmethod
    def connected(self) -> bool: ...

    @property
    @abstractmethod
    def has_odometry(self) -> bool:
        """The pose and velocities come from the robot's odometry rather than from dead reckoning."""

    @abstractmethod
    def _refusal(self, kind: CommandKind) -> str | None:
        """Why a command of this kind cannot run now (not connected, no head), or None."""

    @abstractmethod
    async def _publish_twist(self, linear: float, angular: float) -> None:
        """Publish one velocity message; raise a LinkDown if the robot cannot be reached."""

    @abstractmethod
    async def _publish_head(self, pan: float, tilt: float, duration_s: float) -> None:
        """Publish a head target to reach in `duration_s`; raise a LinkDown if the robot cannot be reached."""

    def _show_stopped(self) -> None:
        """After stop() told the robot zero: show the base at rest unless odometry reports it."""
        if not self.has_odometry:
            self._v = self._w = 0.0

    # ------------------------------------------------------------ protocol

    def state(self) -> RobotState:
        pan, tilt = self._measured_head or self._head_pose(time.monotonic())
        return RobotState(
            x_m=self._x,
            y_m=self._y,
            heading_rad=wrap_angle(self._heading),
            head_pan_rad=pan,
            head_tilt_rad=tilt,
            linear_velocity_mps=self._v,
            angular_velocity_radps=self._w,
            base_command=self._base.command.name if self._base.command else None,
            base_command_id=self._base.command.id if self._base.command else None,
            head_command=self._head.command.name if self._head.command else None,
            head_command_id=self._head.command.id if self._head.command else None,
            connected=self.connected,
            stamp=Stamp.now(),
        )

    async def stop(self) -> None:
        await self._cancel_motion(CommandStatus.PREEMPTED, "stopped", remember=True)
        head_was_moving = await self._cancel_head(CommandStatus.PREEMPTED, "stopped")
        self._show_stopped()
        try:
            await self._publish_twist(0.0, 0.0)
            if head_was_moving:  # only a robot with a head topic runs head commands
                await self._publish_head(*self._head_pose(time.monotonic()), 0.0)
        except LinkDown:
            self._zero_pending = True
        self._notify(force=True)

    async def _run(self, command: RobotCommand) -> Outcome:
        kind = command.kind
        if kind is CommandKind.SLOWDOWN:
            return self._slow_down(command)
        if kind is CommandKind.CONTINUE and self._interrupted is None:
            detail = "nothing to continue: no motion was stopped"
            return Outcome(CommandStatus.COMPLETED, Stamp.now(), detail, 0.0)
        if (reason := self._refusal(kind)) is not None:
            return Outcome(CommandStatus.FAILED, None, reason)
        loop = asyncio.get_running_loop()
        if kind in BASE_KINDS:
            await self._cancel_motion(CommandStatus.PREEMPTED, f"pre-empted by {command.name.value}")
            channel = self._base
            motion = self._make_motion(command)
            self._interrupted = None
            channel.begin(command, time.monotonic(), acknowledged=False)
            self._motion = motion
            motion.task = loop.create_task(self._stream(motion), name=f"{self.kind}-stream-{command.id}")
        elif kind in HEAD_KINDS:
            await self._cancel_head(CommandStatus.PREEMPTED, f"pre-empted by {command.name.value}")
            channel = self._head
            channel.begin(command, time.monotonic(), acknowledged=False)
            self._head_task = loop.create_task(
                self._move_head(command), name=f"{self.kind}-head-{command.id}"
            )
        else:  # pragma: no cover - the vocabulary is closed
            raise ValueError(f"{type(self).__name__} cannot run commands of kind {kind}")
        future = channel.future
        assert future is not None
        self._notify(force=True)
        try:
            return await future
        except asyncio.CancelledError:
            if channel.command is command:  # the caller gave up on it: stop that channel
                if channel is self._base:
                    await self._cancel_motion(CommandStatus.PREEMPTED, "cancelled")
                    with contextlib.suppress(LinkDown):
                        await self._publish_twist(0.0, 0.0)
                else:
                    await self._cancel_head(CommandStatus.PREEMPTED, "cancelled")
            raise

    # ------------------------------------------------------------ base

    def _make_motion(self, command: RobotCommand) -> Motion:
        if command.kind is CommandKind.CONTINUE:
            resumed = self._interrupted
            assert resumed is not None
            return Motion(command, resumed.rotate, resumed.linear, resumed.angular, resumed.remaining)
        params, sign = command.params, command.spec.direction
        if command.kind is CommandKind.ROTATE:
            assert params.angle_rad is not None and params.angular_speed_radps is not None
            speed = min(params.angular_speed_radps, self.config.max_angular_speed_radps)
            return Motion(command, True, 0.0, sign * speed, params.angle_rad)
        assert params.distance_m is not None and params.linear_speed_mps is not None
        speed = min(params.linear_speed_mps, self.config.max_linear_speed_mps)
        return Motion(command, False, sign * speed, 0.0, params.distance_m)

    def _advance(self, motion: Motion, now: float) -> None:
        """Account for the time since the last update: distance used up and, without odometry,
        the dead-reckoned pose."""
        dt = max(0.0, now - motion.last_t)
        motion.last_t = now
        motion.remaining -= motion.speed * dt
        if not self.has_odometry:
            self._x, self._y, self._heading = integrate_pose(
                self._x, self._y, self._heading, self._v, self._w, dt
            )

    async def _stream(self, motion: Motion) -> None:
        period = 1.0 / self.config.publish_rate_hz
        loop = asyncio.get_running_loop()
        motion.last_t = loop.time()
        next_publish = motion.last_t
        try:
            while True:
                now = loop.time()
                self._advance(motion, now)
                # Done, or due to end within the clock's tolerance (a last tick there would be one too many).
                if motion.remaining <= motion.speed * TICK_TOLERANCE_S:
                    break
                tick_due = now >= next_publish - TICK_TOLERANCE_S
                if tick_due or motion.changed.is_set():
                    motion.changed.clear()
                    await self._publish_twist(motion.linear, motion.angular)
                    self._base.acknowledge()
                    if not self.has_odometry:
                        self._v, self._w = motion.linear, motion.angular
                    self._notify()
                    if tick_due:
                        # On the fixed grid; after a stall, skip the missed ticks rather than burst.
                        # A clock read a hair before the tick is that tick: the grid moves on by one.
                        missed = max(0, math.floor((now - next_publish) / period))
                        next_publish += period * (missed + 1)
                wake_at = min(next_publish, now + motion.remaining / motion.speed)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(motion.changed.wait(), max(0.0, wake_at - loop.time()))
            await self._publish_twist(0.0, 0.0)
        except LinkDown as exc:
            self._zero_pending = True
            self._finish_motion(motion, CommandStatus.FAILED, str(exc))
            return
        self._finish_motion(motion, CommandStatus.COMPLETED, None)

    def _finish_motion(self, motion: Motion, status: CommandStatus, detail: str | None) -> None:
        if self._motion is not motion:
            return
        self._motion = None
        if not self.has_odometry:
            self._v = self._w = 0.0
        self._base.finish(status, time.monotonic(), detail)
        self._notify(force=True)

    async def _cancel_motion(self, status: CommandStatus, detail: str, *, remember: bool = False) -> None:
        motion = self._motion
        if motion is None:
            return
        self._motion = None
        if motion.task is not None and motion.task is not asyncio.current_task():
            motion.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await motion.task
        self._advance(motion, asyncio.get_running_loop().time())
        if remember and motion.remaining > 1e-9:
            self._interrupted = motion
        self._base.finish(status, time.monotonic(), detail)

    def _slow_down(self, command: RobotCommand) -> Outcome:
        motion = self._motion
        if motion is None:
            detail = "no base motion running: nothing to slow down"
            return Outcome(CommandStatus.COMPLETED, Stamp.now(), detail, 0.0)
        assert command.params.factor is not None
        self._advance(motion, asyncio.get_running_loop().time())  # the distance so far ran at the old speed
        motion.linear *= command.params.factor
        motion.angular *= command.params.factor
        motion.changed.set()  # publish the new speed now, not at the next tick
        return Outcome(
            CommandStatus.COMPLETED,
            Stamp.now(),
            f"{motion.command.name.value} slowed by a factor {command.params.factor:g}",
            0.0,
        )

    # ------------------------------------------------------------ head

    def _head_pose(self, now: float) -> tuple[float, float]:
        if self._head_segment is None:
            return self._pan, self._tilt
        return self._head_segment.at(now)

    async def _move_head(self, command: RobotCommand) -> None:
        assert command.params.angular_speed_radps is not None
        speed = min(command.params.angular_speed_radps, self.config.max_head_speed_radps)
        try:
            # Planned from the commanded pose, so that a relative command means the same on any robot.
            for pan, tilt, hold in head_waypoints(command, self._pan, self._tilt):
                target = clamp_head(pan, tilt, self.config.pan_limits_rad, self.config.tilt_limits_rad)
                start = (self._pan, self._tilt)
                duration = max(abs(target[0] - start[0]), abs(target[1] - start[1])) / speed
                if duration > 0:
                    await self._publish_head(*target, duration)
                    self._head.acknowledge()
                    self._head_segment = _HeadSegment(start, target, time.monotonic(), duration)
                    self._notify(force=True)
                    await asyncio.sleep(duration)
                self._pan, self._tilt = target
                self._head_segment = None
                if hold > 0:
                    await asyncio.sleep(hold)
        except LinkDown as exc:
            self._head.acknowledge()
            self._head_task = None
            self._head.finish(CommandStatus.FAILED, time.monotonic(), str(exc))
            return
        self._head.acknowledge()  # a command already at its target is acknowledged without a publish
        self._head_task = None
        self._head.finish(CommandStatus.COMPLETED, time.monotonic())
        self._notify(force=True)

    async def _cancel_head(self, status: CommandStatus, detail: str) -> bool:
        """Cancel the running head motion; True if the head was moving (it then needs a hold)."""
        task = self._head_task
        if task is None:
            return False
        self._head_task = None
        now = time.monotonic()
        moving = self._head_segment is not None
        if task is not asyncio.current_task():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._pan, self._tilt = self._head_pose(now)
        self._head_segment = None
        self._head.finish(status, now, detail)
        return moving
