"""The closed vocabulary of robot commands, their parameters (SI units) and their validation.

Every command the wizard, the remote page or a model suggestion can send is one of `CommandName`.
A `RobotCommand` carries fully resolved parameters: the defaults of the study design
(`CommandDefaults`) are filled in when the command is made, so the event log records exactly what
the robot was asked to do, not what it would have been asked under some later default.

Frame and sign conventions (REP 103): x forward, y left, z up; positive turns are counter-clockwise
(left). During a trial the robot faces the participant, so `move_closer` drives forward and
`move_away` backward. Head pan is positive to the left, head tilt is positive looking *up*.
"""

from __future__ import annotations

import math
import re
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from study_app.clock import monotonic_ns, utcnow


class CommandName(StrEnum):
    MOVE_CLOSER = "move_closer"
    MOVE_AWAY = "move_away"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"
    LOOK_UP = "look_up"
    LOOK_DOWN = "look_down"
    STOP = "stop"
    # The acknowledgements of the paper's gesture set (Laplaza et al., section IV).
    ATTENTION = "attention"
    YES = "yes"
    NO = "no"
    SHRUG = "shrug"
    GREETING = "greeting"
    COME = "come"
    BACK = "back"
    TURNBACK = "turnback"
    SLOWDOWN = "slowdown"
    CONTINUE = "continue"


CommandSource = Literal["wizard", "remote", "model"]
COMMAND_SOURCES: tuple[str, ...] = ("wizard", "remote", "model")


class CommandKind(StrEnum):
    """What part of the robot a command drives; adapters dispatch on this, never on the name."""

    TRANSLATE = "translate"  # base drives straight by distance_m (sign from the spec's direction)
    ROTATE = "rotate"  # base turns in place by angle_rad
    HEAD_RELATIVE = "head_relative"  # head tilts by angle_rad from where it is
    HEAD_GESTURE = "head_gesture"  # a scripted head motion (nod, shake, ...) of amplitude angle_rad
    HEAD_ATTENTION = "head_attention"  # head to straight ahead and level: looking at the participant
    SLOWDOWN = "slowdown"  # scales the speed of the running base motion by factor
    CONTINUE = "continue"  # resumes the base motion that the last stop interrupted
    STOP = "stop"


# Parameter names per kind. `angle_deg` is accepted on input wherever `angle_rad` is, and converted.
_KIND_PARAMS: dict[CommandKind, frozenset[str]] = {
    CommandKind.TRANSLATE: frozenset({"distance_m", "linear_speed_mps", "hold"}),
    CommandKind.ROTATE: frozenset({"angle_rad", "angular_speed_radps", "hold"}),
    CommandKind.HEAD_RELATIVE: frozenset({"angle_rad", "angular_speed_radps", "hold"}),
    CommandKind.HEAD_GESTURE: frozenset({"angle_rad", "angular_speed_radps"}),
    CommandKind.HEAD_ATTENTION: frozenset({"angular_speed_radps"}),
    CommandKind.SLOWDOWN: frozenset({"factor"}),
    CommandKind.CONTINUE: frozenset(),
    CommandKind.STOP: frozenset(),
}


@dataclass(frozen=True)
class CommandSpec:
    """How a command behaves and how a console may present it.

    `direction` is the sign applied to the (always positive) distance or angle: +1 forward / left / up.
    `shortcut` is a suggested key (KeyboardEvent.key); the console may rebind it. `gestures` are the
    labels of the paper's gesture set that ask for this command.
    """

    name: CommandName
    kind: CommandKind
    label: str
    description: str
    direction: int = 1
    shortcut: str | None = None
    gestures: tuple[str, ...] = ()

    @property
    def params(self) -> frozenset[str]:
        return _KIND_PARAMS[self.kind]


COMMAND_SPECS: dict[CommandName, CommandSpec] = {
    spec.name: spec
    for spec in (
        CommandSpec(
            CommandName.MOVE_CLOSER,
            CommandKind.TRANSLATE,
            "Move closer",
            "Drive forward, towards the participant.",
            +1,
            "w",
        ),
        CommandSpec(
            CommandName.MOVE_AWAY,
            CommandKind.TRANSLATE,
            "Move away",
            "Drive backward, away from the participant.",
            -1,
            "s",
        ),
        CommandSpec(
            CommandName.TURN_LEFT,
            CommandKind.ROTATE,
            "Turn left",
            "Turn in place counter-clockwise.",
            +1,
            "a",
            ("left",),
        ),
        CommandSpec(
            CommandName.TURN_RIGHT,
            CommandKind.ROTATE,
            "Turn right",
            "Turn in place clockwise.",
            -1,
            "d",
            ("right",),
        ),
        CommandSpec(CommandName.LOOK_UP, CommandKind.HEAD_RELATIVE, "Look up", "Tilt the head up.", +1, "r"),
        CommandSpec(
            CommandName.LOOK_DOWN, CommandKind.HEAD_RELATIVE, "Look down", "Tilt the head down.", -1, "f"
        ),
        CommandSpec(
            CommandName.STOP, CommandKind.STOP, "Stop", "Stop everything at once.", +1, " ", ("stop",)
        ),
        CommandSpec(
            CommandName.ATTENTION,
            CommandKind.HEAD_ATTENTION,
            "Attention",
            "Look at the participant: head to straight ahead, level.",
            +1,
            "1",
            ("attention",),
        ),
        CommandSpec(
            CommandName.YES, CommandKind.HEAD_GESTURE, "Yes", "Nod the head twice.", +1, "2", ("yes",)
        ),
        CommandSpec(
            CommandName.NO, CommandKind.HEAD_GESTURE, "No", "Shake the head twice.", +1, "3", ("no",)
        ),
        CommandSpec(
            CommandName.SHRUG,
            CommandKind.HEAD_GESTURE,
            "Shrug",
            "A puzzled look: head up and aside, a pause, then back.",
            +1,
            "4",
            ("shrug",),
        ),
        CommandSpec(
            CommandName.GREETING,
            CommandKind.HEAD_GESTURE,
            "Greeting",
            "Look at the participant and bow the head once.",
            +1,
            "5",
            ("greeting",),
        ),
        CommandSpec(
            CommandName.COME,
            CommandKind.TRANSLATE,
            "Come",
            "Drive forward to reach the participant.",
            +1,
            "6",
            ("come",),
        ),
        CommandSpec(CommandName.BACK, CommandKind.TRANSLATE, "Back", "Drive backward.", -1, "7", ("back",)),
        CommandSpec(
            CommandName.TURNBACK,
            CommandKind.ROTATE,
            "Turn back",
            "Turn round in place (180 degrees).",
            +1,
            "8",
            ("turnback",),
        ),
        CommandSpec(
            CommandName.SLOWDOWN,
            CommandKind.SLOWDOWN,
            "Slow down",
            "Reduce the speed of the running base motion.",
            +1,
            "9",
            ("slowdown",),
        ),
        CommandSpec(
            CommandName.CONTINUE,
            CommandKind.CONTINUE,
            "Continue",
            "Resume the base motion that the last stop interrupted.",
            +1,
            "0",
            ("continue",),
        ),
    )
}

# Gesture labels of the paper's data set (static and dynamic) -> the command they ask for.
# `random` and `static` are not communicative: they map to no command.
GESTURE_TO_COMMAND: dict[str, CommandName | None] = {
    **{gesture: spec.name for spec in COMMAND_SPECS.values() for gesture in spec.gestures},
    "random": None,
    "static": None,
}


def command_for_gesture(label: str) -> CommandName | None:
    """The command a recognised gesture asks for, or None for the non-communicative classes."""
    key = label.strip().lower().replace("-", "").replace("_", "").replace(" ", "")
    if key not in GESTURE_TO_COMMAND:
        known = ", ".join(sorted(GESTURE_TO_COMMAND))
        raise ValueError(f"unknown gesture label {label!r}; known labels: {known}")
    return GESTURE_TO_COMMAND[key]


def command_spec(name: str | CommandName) -> CommandSpec:
    try:
        return COMMAND_SPECS[CommandName(name)]
    except ValueError:
        known = ", ".join(c.value for c in CommandName)
        raise ValueError(f"unknown robot command {name!r}; known commands: {known}") from None


class _DegreesAccepted(BaseModel):
    """Lets study designs write `turn_angle_deg: 45` for any `..._rad` field."""

    @model_validator(mode="before")
    @classmethod
    def _degrees_to_radians(cls, data: Any) -> Any:
        if not isinstance(data, Mapping):
            return data
        converted = dict(data)
        for key in list(converted):
            if not key.endswith("_deg"):
                continue
            target = key[: -len("_deg")] + "_rad"
            if target not in cls.model_fields:
                continue  # left for extra="forbid" to report
            if target in converted:
                raise ValueError(f"give {target} or {key}, not both")
            degrees = converted.pop(key)
            if isinstance(degrees, bool) or not isinstance(degrees, int | float):
                raise ValueError(f"{key} must be a number of degrees, got {degrees!r}")
            converted[target] = math.radians(degrees)
        return converted


class CommandLimits(_DegreesAccepted):
    """Upper bounds a command's parameters are checked against (the study's safety envelope)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_distance_m: float = Field(default=3.0, gt=0)
    max_angle_rad: float = Field(default=2 * math.pi, gt=0)
    max_linear_speed_mps: float = Field(default=0.6, gt=0)
    max_angular_speed_radps: float = Field(default=1.5, gt=0)
    max_head_angle_rad: float = Field(default=math.pi / 2, gt=0)
    max_head_speed_radps: float = Field(default=2.0, gt=0)
    min_slowdown_factor: float = Field(default=0.1, gt=0, le=1)


class CommandDefaults(_DegreesAccepted):
    """The parameter values a command gets when it does not name them; a study design supplies these.

    Any `..._rad` field may be given in degrees as `..._deg`.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    move_distance_m: float = Field(default=0.5, gt=0)
    come_distance_m: float = Field(default=1.0, gt=0)
    back_distance_m: float = Field(default=0.5, gt=0)
    turn_angle_rad: float = Field(default=math.pi / 4, gt=0)
    turnback_angle_rad: float = Field(default=math.pi, gt=0)
    look_angle_rad: float = Field(default=math.radians(20), gt=0)
    linear_speed_mps: float = Field(default=0.3, gt=0)
    angular_speed_radps: float = Field(default=math.radians(45), gt=0)  # 45°/s
    head_speed_radps: float = Field(default=1.0, gt=0)
    nod_amplitude_rad: float = Field(default=0.25, gt=0)
    shake_amplitude_rad: float = Field(default=0.35, gt=0)
    shrug_amplitude_rad: float = Field(default=0.2, gt=0)
    greeting_amplitude_rad: float = Field(default=0.3, gt=0)
    slowdown_factor: float = Field(default=0.5, gt=0, le=1)
    limits: CommandLimits = CommandLimits()  # frozen: one shared default is safe

    @model_validator(mode="after")
    def _defaults_within_limits(self) -> CommandDefaults:
        # Every default must itself pass validation, or a command without parameters would fail.
        for name in CommandName:
            try:
                make_command(name, defaults=self)
            except ValueError as exc:
                raise ValueError(f"the defaults give {name.value} invalid parameters: {exc}") from None
        return self


class CommandParams(BaseModel):
    """Resolved parameters; a field a command does not use is None."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    distance_m: float | None = None
    angle_rad: float | None = None
    linear_speed_mps: float | None = None
    angular_speed_radps: float | None = None
    factor: float | None = None
    # Hold-to-move (remote page): the motion runs to the limit of its range until a stop ends it.
    hold: bool = False


_ID_PATTERN = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")


class RobotCommand(BaseModel):
    """One command as issued. `issued_at_mono_ns` is this server's `time.monotonic_ns()` when the
    command entered the server (never a browser's clock): the stale-command gate compares against it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str = Field(default_factory=lambda: uuid.uuid4().hex, pattern=_ID_PATTERN.pattern)
    name: CommandName
    params: CommandParams = Field(default_factory=CommandParams)
    source: CommandSource = "wizard"
    issued_at_wall: datetime = Field(default_factory=utcnow)  # UTC, naive like study_app.clock
    issued_at_mono_ns: int = Field(default_factory=monotonic_ns, ge=0)

    @field_validator("issued_at_wall")
    @classmethod
    def _naive_utc(cls, value: datetime) -> datetime:
        # The app stores naive UTC (study_app.clock); an aware time is converted, not mislabelled.
        return value.astimezone(UTC).replace(tzinfo=None) if value.tzinfo is not None else value

    @property
    def spec(self) -> CommandSpec:
        return COMMAND_SPECS[self.name]

    @property
    def kind(self) -> CommandKind:
        return self.spec.kind

    def age_s(self, now_mono_ns: int | None = None) -> float:
        now = monotonic_ns() if now_mono_ns is None else now_mono_ns
        return (now - self.issued_at_mono_ns) / 1e9

    def to_payload(self) -> dict[str, Any]:
        """JSON-ready dict for the event log; `parse_command(payload)` rebuilds the same command."""
        return self.model_dump(mode="json")


_DEFAULT_DISTANCE = {
    CommandName.MOVE_CLOSER: "move_distance_m",
    CommandName.MOVE_AWAY: "move_distance_m",
    CommandName.COME: "come_distance_m",
    CommandName.BACK: "back_distance_m",
}
_DEFAULT_ANGLE = {
    CommandName.TURN_LEFT: "turn_angle_rad",
    CommandName.TURN_RIGHT: "turn_angle_rad",
    CommandName.TURNBACK: "turnback_angle_rad",
    CommandName.LOOK_UP: "look_angle_rad",
    CommandName.LOOK_DOWN: "look_angle_rad",
    CommandName.YES: "nod_amplitude_rad",
    CommandName.NO: "shake_amplitude_rad",
    CommandName.SHRUG: "shrug_amplitude_rad",
    CommandName.GREETING: "greeting_amplitude_rad",
}


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


def _positive_within(name: str, value: float, limit: float, unit: str, limit_name: str) -> float:
    if value <= 0:
        raise ValueError(
            f"{name}={value:g} must be positive: the command's direction gives the sign "
            f"(use the opposite command to go the other way)"
        )
    if value > limit + 1e-12:
        raise ValueError(f"{name}={value:g} {unit} exceeds the limit of {limit:g} {unit} ({limit_name})")
    return value


def _normalise_angle_input(params: dict[str, Any]) -> dict[str, Any]:
    if "angle_deg" not in params:
        return params
    if "angle_rad" in params:
        raise ValueError("give angle_rad or angle_deg, not both")
    resolved = dict(params)
    resolved["angle_rad"] = math.radians(_number("angle_deg", resolved.pop("angle_deg")))
    return resolved


def resolve_params(
    name: str | CommandName, params: Mapping[str, Any] | None = None, defaults: CommandDefaults | None = None
) -> CommandParams:
    """Check a command's parameters against its kind and the limits, and fill in the defaults."""
    spec = command_spec(name)
    given = _normalise_angle_input(dict(params or {}))
    unknown = set(given) - spec.params
    if unknown:
        accepted = ", ".join(sorted(spec.params | ({"angle_deg"} if "angle_rad" in spec.params else set())))
        raise ValueError(
            f"{spec.name.value} does not take {', '.join(sorted(unknown))}; it takes: {accepted or 'nothing'}"
        )
    d = defaults or _DEFAULTS
    limits = d.limits
    hold = given.get("hold", False)
    if not isinstance(hold, bool):
        raise ValueError(f"hold must be true or false, got {hold!r}")
    values = {key: _number(key, value) for key, value in given.items() if key != "hold"}

    resolved: dict[str, Any] = {"hold": hold}
    if spec.kind is CommandKind.TRANSLATE:
        fallback = limits.max_distance_m if hold else getattr(d, _DEFAULT_DISTANCE[spec.name])
        resolved["distance_m"] = _positive_within(
            "distance_m", values.get("distance_m", fallback), limits.max_distance_m, "m", "max_distance_m"
        )
        resolved["linear_speed_mps"] = _positive_within(
            "linear_speed_mps",
            values.get("linear_speed_mps", d.linear_speed_mps),
            limits.max_linear_speed_mps,
            "m/s",
            "max_linear_speed_mps",
        )
    elif spec.kind is CommandKind.ROTATE:
        fallback = limits.max_angle_rad if hold else getattr(d, _DEFAULT_ANGLE[spec.name])
        resolved["angle_rad"] = _positive_within(
            "angle_rad", values.get("angle_rad", fallback), limits.max_angle_rad, "rad", "max_angle_rad"
        )
        resolved["angular_speed_radps"] = _positive_within(
            "angular_speed_radps",
            values.get("angular_speed_radps", d.angular_speed_radps),
            limits.max_angular_speed_radps,
            "rad/s",
            "max_angular_speed_radps",
        )
    elif spec.kind in (CommandKind.HEAD_RELATIVE, CommandKind.HEAD_GESTURE, CommandKind.HEAD_ATTENTION):
        if spec.kind is not CommandKind.HEAD_ATTENTION:
            fallback = limits.max_head_angle_rad if hold else getattr(d, _DEFAULT_ANGLE[spec.name])
            resolved["angle_rad"] = _positive_within(
                "angle_rad",
                values.get("angle_rad", fallback),
                limits.max_head_angle_rad,
                "rad",
                "max_head_angle_rad",
            )
        resolved["angular_speed_radps"] = _positive_within(
            "angular_speed_radps",
            values.get("angular_speed_radps", d.head_speed_radps),
            limits.max_head_speed_radps,
            "rad/s",
            "max_head_speed_radps",
        )
    elif spec.kind is CommandKind.SLOWDOWN:
        factor = values.get("factor", d.slowdown_factor)
        if not limits.min_slowdown_factor <= factor <= 1:
            raise ValueError(
                f"factor={factor:g} must lie in [{limits.min_slowdown_factor:g}, 1] (min_slowdown_factor)"
            )
        resolved["factor"] = factor
    return CommandParams(**resolved)


def make_command(
    name: str | CommandName,
    *,
    source: str = "wizard",
    defaults: CommandDefaults | None = None,
    command_id: str | None = None,
    issued_at_wall: datetime | None = None,
    issued_at_mono_ns: int | None = None,
    **params: Any,
) -> RobotCommand:
    """Build a validated command, e.g. `make_command("turn_left", angle_deg=30, source="remote")`."""
    spec = command_spec(name)
    if source not in COMMAND_SOURCES:
        raise ValueError(f"unknown command source {source!r}; expected one of {', '.join(COMMAND_SOURCES)}")
    if command_id is not None and not (isinstance(command_id, str) and _ID_PATTERN.match(command_id)):
        raise ValueError(f"command id {command_id!r} must be 1-64 characters of letters, digits, _ . : -")
    fields: dict[str, Any] = {
        "name": spec.name,
        "params": resolve_params(spec.name, params, defaults),
        "source": source,
    }
    if command_id is not None:
        fields["id"] = command_id
    if issued_at_wall is not None:
        fields["issued_at_wall"] = issued_at_wall
    if issued_at_mono_ns is not None:
        fields["issued_at_mono_ns"] = issued_at_mono_ns
    return RobotCommand(**fields)


def head_waypoints(command: RobotCommand, pan: float, tilt: float) -> list[tuple[float, float, float]]:
    """The head motion of a head command from the head's current (pan, tilt): a list of
    (pan, tilt, hold seconds once reached). Adapters clamp the targets to their joint limits."""
    amplitude = command.params.angle_rad or 0.0
    match command.name:
        case CommandName.LOOK_UP:
            return [(pan, tilt + amplitude, 0.0)]
        case CommandName.LOOK_DOWN:
            return [(pan, tilt - amplitude, 0.0)]
        case CommandName.ATTENTION:
            return [(0.0, 0.0, 0.0)]
        case CommandName.YES:  # two nods
            return [(pan, tilt - amplitude, 0.0), (pan, tilt, 0.0)] * 2
        case CommandName.NO:  # two shakes
            return [(pan + amplitude, tilt, 0.0), (pan - amplitude, tilt, 0.0)] * 2 + [(pan, tilt, 0.0)]
        case CommandName.SHRUG:  # a puzzled look aside and up, a pause, then back
            return [(pan + amplitude, tilt + amplitude, 0.4), (pan, tilt, 0.0)]
        case CommandName.GREETING:  # face the participant, a short bow, face them again
            return [(0.0, 0.0, 0.0), (0.0, -amplitude, 0.2), (0.0, 0.0, 0.0)]
    raise ValueError(f"{command.name.value} is not a head command")


_ENVELOPE_KEYS = frozenset(
    {"id", "name", "command", "source", "params", "issued_at_wall", "issued_at_mono_ns"}
)
_ALL_PARAM_KEYS = frozenset().union(*_KIND_PARAMS.values()) | {"angle_deg"}


def parse_command(data: Any, *, defaults: CommandDefaults | None = None) -> RobotCommand:
    """Build a command from a JSON-like dict, e.g. from a console message or an event payload.

    Accepted keys: `name` (or `command`), optional `id`, `source`, `issued_at_wall` (ISO text),
    `issued_at_mono_ns`, and parameters either nested under `params` or at the top level.
    Missing issue times are stamped now. Anything else is refused with a ValueError.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"a robot command must be a JSON object, got {type(data).__name__}")
    unknown = set(data) - _ENVELOPE_KEYS - _ALL_PARAM_KEYS
    if unknown:
        raise ValueError(f"unknown field(s) in robot command: {', '.join(sorted(map(str, unknown)))}")
    if "name" in data and "command" in data:
        raise ValueError("give the command as name or command, not both")
    name = data.get("name", data.get("command"))
    if not isinstance(name, str):
        raise ValueError('a robot command needs a name, e.g. {"name": "turn_left"}')

    nested = data.get("params") or {}
    if not isinstance(nested, Mapping):
        raise ValueError("params must be an object")
    flat = {key: value for key, value in data.items() if key in _ALL_PARAM_KEYS}
    clash = set(nested) & set(flat)
    if clash:
        twice = ", ".join(sorted(clash))
        raise ValueError(f"parameter(s) given twice, in params and at the top level: {twice}")
    # A stored payload lists every field with None for those the command does not use: drop those.
    params = {key: value for key, value in {**nested, **flat}.items() if value is not None}
    if params.get("hold") is False:
        params.pop("hold")

    wall = data.get("issued_at_wall")
    if isinstance(wall, str):
        try:
            wall = datetime.fromisoformat(wall)
        except ValueError:
            raise ValueError(f"issued_at_wall {wall!r} is not an ISO 8601 time") from None
    mono = data.get("issued_at_mono_ns")
    if mono is not None and (isinstance(mono, bool) or not isinstance(mono, int) or mono < 0):
        raise ValueError(f"issued_at_mono_ns must be a non-negative integer, got {mono!r}")
    return make_command(
        name,
        source=data.get("source", "wizard"),
        defaults=defaults,
        command_id=data.get("id"),
        issued_at_wall=wall,
        issued_at_mono_ns=mono,
        **params,
    )


_DEFAULTS = CommandDefaults.model_construct()  # validated once below; construct avoids recursion
CommandDefaults.model_validate(_DEFAULTS.model_dump())
