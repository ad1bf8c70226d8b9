"""Server-side answer validation: type, range, step, allowed choices, completeness."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from study_app.questionnaire.exceptions import AnswerInvalid
from study_app.questionnaire.library import get_instrument
from study_app.questionnaire.validation import validate_answer, validate_complete

KIRBY = get_instrument("kirby_hri")
TLX = get_instrument("nasa_tlx")
DEMOGRAPHICS = get_instrument("demographics")
SUS = get_instrument("sus")


def reason(instrument, item_key, value) -> str:  # type: ignore[no-untyped-def]
    with pytest.raises(AnswerInvalid) as caught:
        validate_answer(instrument, item_key, value)
    assert caught.value.item_key == item_key
    assert isinstance(caught.value, ValueError)
    return caught.value.reason


@given(st.integers(min_value=1, max_value=7))
def test_every_point_of_a_seven_point_item_is_accepted_as_an_int(point: int) -> None:
    for item in KIRBY.items_in_order:
        assert validate_answer(KIRBY, item.key, point) == point
        assert type(validate_answer(KIRBY, item.key, str(point))) is int
        assert validate_answer(KIRBY, item.key, float(point)) == point


@given(st.integers().filter(lambda value: not 1 <= value <= 7))
def test_points_outside_the_scale_are_refused(point: int) -> None:
    assert "out of range" in reason(KIRBY, "sec_safe", point)


@pytest.mark.parametrize("value", [3.5, "3.5", "three", True, [4], {"v": 4}, math.nan, math.inf])
def test_non_integer_ratings_are_refused(value: object) -> None:
    reason(KIRBY, "soc_positive", value)


def test_the_reason_says_what_is_wrong() -> None:
    assert reason(SUS, "q1", 6) == "out of range: 6 is not between 1 and 5"
    assert reason(KIRBY, "sec_safe", True) == "expected a number, got true"
    assert "no such item" in reason(KIRBY, "sec_unsafe", 3)
    assert "no value given" in reason(KIRBY, "sec_safe", None)
    assert str(AnswerInvalid("sec_safe", "out of range")) == "item 'sec_safe': out of range"


@given(st.integers(min_value=0, max_value=20))
def test_slider_accepts_every_step_and_normalizes_float_noise(step: int) -> None:
    assert validate_answer(TLX, "effort", step * 5) == step * 5
    noisy = validate_answer(TLX, "effort", step * 5 + 1e-9)
    assert noisy == step * 5 and type(noisy) is int


@pytest.mark.parametrize(
    ("value", "fragment"), [(52, "not a step of 5"), (105, "out of range"), (-5, "out of range")]
)
def test_slider_refuses_off_grid_and_out_of_range_values(value: float, fragment: str) -> None:
    assert fragment in reason(TLX, "mental_demand", value)


def test_number_item_checks_range_and_whole_steps() -> None:
    assert validate_answer(DEMOGRAPHICS, "age", "34") == 34
    assert "out of range" in reason(DEMOGRAPHICS, "age", 17)
    assert "not a step of 1" in reason(DEMOGRAPHICS, "age", 30.5)


def test_choice_accepts_its_values_in_either_spelling_and_refuses_others() -> None:
    assert validate_answer(DEMOGRAPHICS, "gender", 2) == 2
    assert validate_answer(DEMOGRAPHICS, "gender", " 2 ") == 2
    assert "not one of the allowed choices (1, 2, 3, 4)" in reason(DEMOGRAPHICS, "gender", 5)
    assert "expected one of the choice values" in reason(DEMOGRAPHICS, "gender", 2.0)
    assert "expected one of the choice values" in reason(DEMOGRAPHICS, "gender", True)


def test_text_is_trimmed_and_limited() -> None:
    assert validate_answer(DEMOGRAPHICS, "occupation", "  biology student ") == "biology student"
    assert "empty text" in reason(DEMOGRAPHICS, "occupation", "   ")
    assert "too long: 201 characters, at most 200" in reason(DEMOGRAPHICS, "occupation", "x" * 201)
    assert "expected text" in reason(DEMOGRAPHICS, "occupation", 42)


def test_validate_complete_lists_missing_required_items_in_order() -> None:
    all_answered = {item.key: 4 for item in KIRBY.items_in_order}
    assert validate_complete(KIRBY, all_answered) == []
    partial = {**all_answered, "soc_social": None, "com_near": "  "}
    del partial["nat_hopeful"]
    assert validate_complete(KIRBY, partial) == ["soc_social", "nat_hopeful", "com_near"]
    assert validate_complete(DEMOGRAPHICS, {}) == ["age", "gender", "occupation", "robot_experience"]
