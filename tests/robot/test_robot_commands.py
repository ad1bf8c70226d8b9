"""The closed command vocabulary: names, defaults, limits, degrees, parsing and round trips."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta, timezone

import pytest

from study_app.robot.commands import (
    COMMAND_SPECS,
    CommandDefaults,
    CommandKind,
    CommandLimits,
    CommandName,
    command_for_gesture,
    head_waypoints,
    make_command,
    parse_command,
)

PAPER_TASKS = ["move_closer", "move_away", "turn_right", "turn_left", "look_up", "look_down"]
PAPER_GESTURES = [
    "attention",
    "right",
    "left",
    "stop",
    "yes",
    "shrug",
    "random",
    "static",
    "greeting",
    "continue",
    "turnback",
    "no",
    "slowdown",
    "come",
    "back",
]


def test_vocabulary_covers_the_papers_tasks_and_gestures() -> None:
    names = {c.value for c in CommandName}
    assert set(PAPER_TASKS) | {"stop"} <= names
    for gesture in PAPER_GESTURES:
        command = command_for_gesture(gesture)
        assert command is None or command in names
    assert command_for_gesture("right") is CommandName.TURN_RIGHT
    assert command_for_gesture("Turn-back") is CommandName.TURNBACK
    assert command_for_gesture("come") is CommandName.COME
    assert command_for_gesture("random") is None and command_for_gesture("static") is None
    with pytest.raises(ValueError, match="unknown gesture label 'wave'"):
        command_for_gesture("wave")


def test_every_command_has_a_spec_and_distinct_shortcut() -> None:
    assert set(COMMAND_SPECS) == set(CommandName)
    shortcuts = [spec.shortcut for spec in COMMAND_SPECS.values()]
    assert len(shortcuts) == len(set(shortcuts))
    assert COMMAND_SPECS[CommandName.STOP].shortcut == " "


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("move_closer", {"distance_m": 0.5, "linear_speed_mps": 0.3}),
        ("come", {"distance_m": 1.0, "linear_speed_mps": 0.3}),
        ("back", {"distance_m": 0.5, "linear_speed_mps": 0.3}),
        ("turn_right", {"angle_rad": math.pi / 4, "angular_speed_radps": math.pi / 4}),  # 45°/s
        ("turnback", {"angle_rad": math.pi, "angular_speed_radps": math.pi / 4}),
        ("look_up", {"angle_rad": math.radians(20), "angular_speed_radps": 1.0}),
        ("attention", {"angle_rad": None, "angular_speed_radps": 1.0}),
        ("slowdown", {"factor": 0.5}),
        ("stop", {"distance_m": None, "angle_rad": None}),
    ],
)
def test_defaults_fill_parameters(name: str, expected: dict[str, float | None]) -> None:
    params = make_command(name).params
    for field, value in expected.items():
        if value is None:
            assert getattr(params, field) is None
        else:
            assert getattr(params, field) == pytest.approx(value)


def test_study_defaults_override_and_accept_degrees() -> None:
    defaults = CommandDefaults(turn_angle_deg=90, move_distance_m=0.8, linear_speed_mps=0.2)
    assert defaults.turn_angle_rad == pytest.approx(math.pi / 2)
    command = make_command("turn_left", defaults=defaults)
    assert command.params.angle_rad == pytest.approx(math.pi / 2)
    assert make_command("move_away", defaults=defaults).params.distance_m == 0.8
    # Explicit parameters win over the defaults.
    assert make_command("move_away", defaults=defaults, distance_m=0.25).params.distance_m == 0.25
    assert make_command("turn_left", angle_deg=30).params.angle_rad == pytest.approx(math.radians(30))


def test_defaults_are_checked_against_their_limits() -> None:
    expected = "move_closer invalid parameters: distance_m=4 m exceeds the limit of 3"
    with pytest.raises(ValueError, match=expected):
        CommandDefaults(move_distance_m=4)
    tight = CommandLimits(max_distance_m=5)
    assert CommandDefaults(move_distance_m=4, limits=tight).move_distance_m == 4
    with pytest.raises(ValueError, match="give turn_angle_rad or turn_angle_deg, not both"):
        CommandDefaults(turn_angle_rad=1, turn_angle_deg=50)
    with pytest.raises(ValueError, match="extra"):
        CommandDefaults(turn_speed=1)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"name": "jump"}, "unknown robot command 'jump'; known commands: move_closer"),
        ({"name": "move_closer", "distance_m": -0.5}, "distance_m=-0.5 must be positive"),
        ({"name": "move_closer", "distance_m": 0}, "distance_m=0 must be positive"),
        ({"name": "move_closer", "distance_m": 3.5}, "distance_m=3.5 m exceeds the limit of 3 m"),
        ({"name": "move_closer", "linear_speed_mps": 2}, "exceeds the limit of 0.6 m/s"),
        ({"name": "turn_left", "angle_deg": 400}, "exceeds the limit of 6.28319 rad"),
        ({"name": "turn_left", "angle_rad": 1, "angle_deg": 50}, "angle_rad or angle_deg, not both"),
        ({"name": "turn_left", "distance_m": 1}, "turn_left does not take distance_m"),
        ({"name": "attention", "angle_rad": 0.2}, "attention does not take angle_rad"),
        ({"name": "stop", "distance_m": 1}, "stop does not take distance_m; it takes: nothing"),
        ({"name": "slowdown", "factor": 0.01}, r"factor=0.01 must lie in \[0.1, 1\]"),
        ({"name": "move_closer", "distance_m": "far"}, "distance_m must be a number"),
        ({"name": "move_closer", "distance_m": float("nan")}, "distance_m must be finite"),
        ({"name": "move_closer", "distance_m": True}, "distance_m must be a number"),
        ({"name": "move_closer", "hold": "yes"}, "hold must be true or false"),
        ({"name": "move_closer", "source": "joystick"}, "unknown command source 'joystick'"),
        ({"name": "move_closer", "id": "bad id!"}, "command id 'bad id!' must be 1-64 characters"),
        ({"name": "move_closer", "speed": 1}, r"unknown field\(s\) in robot command: speed"),
        ({"distance_m": 1}, "a robot command needs a name"),
        ({"name": "move_closer", "params": {"distance_m": 1}, "distance_m": 1}, "given twice"),
        ({"name": "move_closer", "issued_at_wall": "yesterday"}, "is not an ISO 8601 time"),
        ({"name": "move_closer", "issued_at_mono_ns": -5}, "must be a non-negative integer"),
        (["move_closer"], "must be a JSON object, got list"),
    ],
)
def test_bad_commands_raise_clear_value_errors(data: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_command(data)


def test_parse_accepts_flat_or_nested_parameters_and_alias() -> None:
    flat = parse_command({"name": "move_closer", "distance_m": 0.7, "source": "remote"})
    nested = parse_command({"command": "move_closer", "params": {"distance_m": 0.7}, "source": "remote"})
    assert flat.params == nested.params
    assert flat.source == nested.source == "remote"
    assert flat.id != nested.id  # each gets its own id


def test_payload_round_trip_keeps_everything() -> None:
    command = make_command("turn_right", angle_deg=15, source="model", command_id="cmd-7")
    again = parse_command(command.to_payload())
    assert again == command
    assert again.issued_at_mono_ns == command.issued_at_mono_ns


def test_issue_times_are_stamped_and_aware_times_become_naive_utc() -> None:
    before = datetime.now(UTC).replace(tzinfo=None)
    command = parse_command({"name": "stop"})
    assert command.issued_at_wall.tzinfo is None
    assert before <= command.issued_at_wall <= datetime.now(UTC).replace(tzinfo=None)
    assert command.issued_at_mono_ns > 0
    aware = datetime(2025, 3, 1, 12, 0, tzinfo=timezone(timedelta(hours=2)))
    converted = parse_command({"name": "stop", "issued_at_wall": aware.isoformat()})
    assert converted.issued_at_wall == datetime(2025, 3, 1, 10, 0)


def test_hold_runs_to_the_limit_of_the_range() -> None:
    limits = CommandLimits(max_distance_m=2.0)
    defaults = CommandDefaults(limits=limits)
    assert make_command("move_closer", hold=True, defaults=defaults).params.distance_m == 2.0
    assert make_command("turn_left", hold=True).params.angle_rad == pytest.approx(2 * math.pi)
    assert make_command("look_up", hold=True).params.angle_rad == pytest.approx(math.pi / 2)


def test_kinds_and_head_behaviours() -> None:
    assert make_command("come").kind is CommandKind.TRANSLATE
    assert COMMAND_SPECS[CommandName.BACK].direction == -1
    assert COMMAND_SPECS[CommandName.TURN_RIGHT].direction == -1
    nod = head_waypoints(make_command("yes", angle_rad=0.2), 0.1, 0.05)
    assert nod == [(0.1, pytest.approx(-0.15), 0.0), (0.1, 0.05, 0.0)] * 2
    shake = head_waypoints(make_command("no", angle_rad=0.3), 0.0, 0.0)
    assert [p for p, _, _ in shake] == [0.3, -0.3, 0.3, -0.3, 0.0]
    assert head_waypoints(make_command("attention"), 0.7, -0.2) == [(0.0, 0.0, 0.0)]
    with pytest.raises(ValueError, match="move_closer is not a head command"):
        head_waypoints(make_command("move_closer"), 0.0, 0.0)


def test_a_design_without_robot_values_gets_the_vocabularys_defaults() -> None:
    """One source of truth: the paper preset (which names no speeds) runs the vocabulary's defaults."""
    from study_app.studies import service as studies
    from study_app.wizard.service import command_defaults

    design = studies.load_preset("paper").model_dump(mode="json")
    defaults = command_defaults(design)
    vocabulary = CommandDefaults()
    for field in ("move_distance_m", "turn_angle_rad", "look_angle_rad", "linear_speed_mps", "angular_speed_radps"):
        assert getattr(defaults, field) == pytest.approx(getattr(vocabulary, field), abs=1e-12), field
    assert defaults.angular_speed_radps == pytest.approx(math.pi / 4)  # 45°/s, as docs/robot.md says
