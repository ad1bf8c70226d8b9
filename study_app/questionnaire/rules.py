"""The rules an instrument definition must follow, beyond the shape of its fields (definitions.py).

Item rules (which fields apply to which item type, points, poles, ranges, choices), whole-definition
rules (translations, unique keys, scales and their coverage) and the scoring rules' own requirements
(SUS: ten alternately keyed 5-point items; raw and weighted NASA-TLX: the six 0-100 sliders and the
fifteen pairwise comparisons). Each check adds (location, message) pairs to a `Problems`, relative
to the model being validated, so that one pass reports everything and every problem maps to a line.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from study_app.questionnaire.definitions import Anchors, Instrument, Item

# Items answered on an ordered numeric scale: these are the ones scales are made of.
RATING_TYPES: frozenset[str] = frozenset({"likert", "semantic_differential", "slider"})
POINT_TYPES: frozenset[str] = frozenset({"likert", "semantic_differential"})
TLX_DIMENSIONS: tuple[str, ...] = (
    "mental_demand",
    "physical_demand",
    "temporal_demand",
    "performance",
    "effort",
    "frustration",
)
SUS_ITEM_COUNT = 10
SUS_POINTS = 5

Location = tuple[str | int, ...]


class DefinitionProblems(ValueError):
    """Raised inside validators: problems at locations relative to the model being validated."""

    def __init__(self, problems: Sequence[tuple[Location, str]]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(message for _, message in self.problems))


class Problems:
    """Collects (location, message) pairs so that one validation pass reports everything it finds."""

    def __init__(self) -> None:
        self.found: list[tuple[Location, str]] = []

    def add(self, location: Location, message: str) -> None:
        self.found.append((location, message))

    def raise_if_any(self) -> None:
        if self.found:
            raise DefinitionProblems(self.found)


def check_anchors(anchors: Anchors, problems: Problems) -> None:
    """The poles, or a label for every point: not both, not half."""
    if anchors.labels is not None and (anchors.left is not None or anchors.right is not None):
        problems.add((), "give either 'labels' (every point) or 'left'/'right' (the poles), not both")
    if anchors.labels is None and (anchors.left is None or anchors.right is None):
        problems.add((), "give both 'left' and 'right', or 'labels' for every point")


_FIELDS_BY_TYPE: dict[str, frozenset[str]] = {
    "likert": frozenset({"points", "anchors", "reverse"}),
    "semantic_differential": frozenset({"points", "anchors", "reverse", "high_pole"}),
    "slider": frozenset({"min", "max", "step", "anchors", "reverse"}),
    "number": frozenset({"min", "max", "step"}),
    "choice": frozenset({"choices"}),
    "text": frozenset({"max_length"}),
}
_TYPE_SPECIFIC_FIELDS = frozenset().union(*_FIELDS_BY_TYPE.values())


def check_item(item: Item, problems: Problems) -> None:
    """The fields that apply to the item's type, and what each type needs."""
    allowed = _FIELDS_BY_TYPE[item.type]
    for field in sorted(_TYPE_SPECIFIC_FIELDS - allowed):
        value = getattr(item, field)
        given = bool(value) if field == "reverse" else value is not None  # reverse defaults to false
        if given:
            problems.add((field,), f"'{field}' does not apply to a {item.type} item")
    if item.text is None and item.type != "semantic_differential":
        problems.add(("text",), "required field 'text' is missing")
    if item.type in POINT_TYPES:
        _check_points(item, problems)
    if item.type == "semantic_differential":
        _check_poles(item, problems)
    if item.type in {"slider", "number"}:
        _check_numeric_range(item, problems)
    if item.type == "choice":
        _check_choices(item, problems)


def _check_points(item: Item, problems: Problems) -> None:
    if item.points is None:
        problems.add(("points",), f"a {item.type} item needs 'points' (how many answer positions, 2-11)")
        return
    for lang, anchors in (item.anchors or {}).items():
        if anchors.labels is not None and len(anchors.labels) != item.points:
            problems.add(
                ("anchors", lang, "labels"),
                f"wrong points: {len(anchors.labels)} labels for a {item.points}-point item",
            )


def _check_poles(item: Item, problems: Problems) -> None:
    if not item.anchors:
        problems.add(("anchors",), "a semantic differential needs 'anchors' with its left and right poles")
    if item.high_pole is None:
        problems.add(
            ("high_pole",),
            "say which pole scores high ('high_pole: left' or 'right') so that a high score means more "
            "of the scale's quality",
        )
    elif item.reverse != (item.high_pole == "left"):
        expected = "true" if item.high_pole == "left" else "false"
        problems.add(
            ("reverse",),
            f"high_pole is {item.high_pole}, so 'reverse' must be {expected}: answers are recorded 1 at the "
            "left pole to 'points' at the right one",
        )


def _check_numeric_range(item: Item, problems: Problems) -> None:
    if item.type == "slider" and (item.min is None or item.max is None):
        problems.add(("min" if item.min is None else "max",), "a slider needs both 'min' and 'max'")
        return
    if item.min is not None and item.max is not None:
        if item.min >= item.max:
            problems.add(("max",), f"'max' ({item.max}) must be greater than 'min' ({item.min})")
        elif item.step is not None and not _is_whole((item.max - item.min) / item.step):
            problems.add(
                ("step",), f"the range {item.min}-{item.max} is not a whole number of steps of {item.step}"
            )


def _check_choices(item: Item, problems: Problems) -> None:
    if not item.choices or len(item.choices) < 2:
        problems.add(("choices",), "a choice item needs at least two 'choices'")
        return
    seen: set[str] = set()
    for index, choice in enumerate(item.choices):
        # 1 and "1" would be the same answer once stored as JSON text or exported to REDCap.
        if str(choice.value) in seen:
            problems.add(("choices", index, "value"), f"duplicate choice value {choice.value!r}")
        seen.add(str(choice.value))


def _is_whole(value: float) -> bool:
    return math.isclose(value, round(value), abs_tol=1e-9)


# --------------------------------------------------------------------------- whole-definition checks


def check_instrument(instrument: Instrument, problems: Problems) -> None:
    """Everything that needs the whole definition: translations, keys, points, scales, scoring rule."""
    _check_languages(instrument, problems)
    _check_unique_keys(instrument, problems)
    _check_declared_points(instrument, problems)
    membership = _check_scales(instrument, problems)
    _check_scale_coverage(instrument, membership, problems)
    _check_scoring_rule(instrument, membership, problems)


def _localized_fields(instrument: Instrument) -> Iterator[tuple[Location, Mapping[str, Any]]]:
    """Every per-language mapping of the definition, with its location."""
    yield ("title",), instrument.title
    yield ("instructions",), instrument.instructions
    for index, item in enumerate(instrument.items):
        for field in ("text", "title", "section", "anchors"):
            value = getattr(item, field)
            if value is not None:
                yield ("items", index, field), value
        for choice_index, choice in enumerate(item.choices or ()):
            yield ("items", index, "choices", choice_index, "label"), choice.label
    for index, scale in enumerate(instrument.scales):
        yield ("scales", index, "label"), scale.label


def _check_languages(instrument: Instrument, problems: Problems) -> None:
    declared = instrument.languages
    if len(set(declared)) != len(declared):
        problems.add(("languages",), f"a language is declared twice: {', '.join(declared)}")
    for location, texts in _localized_fields(instrument):
        for lang in declared:
            if lang not in texts:
                problems.add(
                    location,
                    f"missing translation: no '{lang}' text (declared languages: {', '.join(declared)})",
                )
        for lang in texts:
            if lang not in declared:
                problems.add(
                    (*location, lang),
                    f"text in undeclared language '{lang}'; add it to 'languages' or remove it",
                )


def _check_unique_keys(instrument: Instrument, problems: Problems) -> None:
    for collection in ("items", "scales"):
        first_at: dict[str, int] = {}
        for index, entry in enumerate(getattr(instrument, collection)):
            if entry.key in first_at:
                problems.add(
                    (collection, index, "key"),
                    f"duplicate key {entry.key!r} (already used by {collection}[{first_at[entry.key]}])",
                )
            else:
                first_at[entry.key] = index


def _check_declared_points(instrument: Instrument, problems: Problems) -> None:
    if instrument.points is None:
        return
    for index, item in enumerate(instrument.items):
        if item.type in POINT_TYPES and item.points is not None and item.points != instrument.points:
            problems.add(
                ("items", index, "points"),
                f"wrong points: {item.points}, but the instrument declares {instrument.points}-point items",
            )


def scale_membership(instrument: Instrument) -> dict[str, str]:
    """item key -> scale key, from the scales' item lists and the items' own `scale` fields."""
    membership: dict[str, str] = {}
    for scale in instrument.scales:
        for key in scale.items:
            membership.setdefault(key, scale.key)
    for item in instrument.items:
        if item.scale is not None:
            membership.setdefault(item.key, item.scale)
    return membership


def _check_scales(instrument: Instrument, problems: Problems) -> dict[str, str]:
    scale_keys = [scale.key for scale in instrument.scales]
    declared = ", ".join(scale_keys) or "(none: add a 'scales' list)"
    items_by_key = {item.key: item for item in instrument.items}
    for index, item in enumerate(instrument.items):
        if item.scale is not None and item.scale not in scale_keys:
            problems.add(
                ("items", index, "scale"), f"unknown scale {item.scale!r}; declared scales: {declared}"
            )
    listed_in: dict[str, str] = {}
    for scale_index, scale in enumerate(instrument.scales):
        for position, key in enumerate(scale.items):
            location: Location = ("scales", scale_index, "items", position)
            member = items_by_key.get(key)
            if member is None:
                problems.add(location, f"scale {scale.key!r} lists unknown item {key!r}")
            elif key in listed_in:
                problems.add(location, f"item {key!r} is already in scale {listed_in[key]!r}")
            elif member.scale is not None and member.scale != scale.key:
                problems.add(
                    location, f"item {key!r} says it belongs to scale {member.scale!r}, not {scale.key!r}"
                )
            listed_in.setdefault(key, scale.key)
        if scale.items:
            unlisted = [
                item.key
                for item in instrument.items
                if item.scale == scale.key and item.key not in scale.items
            ]
            for key in unlisted:
                problems.add(
                    ("scales", scale_index, "items"),
                    f"item {key!r} names scale {scale.key!r} but is not listed in it",
                )
    return {key: scale for key, scale in scale_membership(instrument).items() if scale in scale_keys}


def _check_scale_coverage(instrument: Instrument, membership: dict[str, str], problems: Problems) -> None:
    for scale_index, scale in enumerate(instrument.scales):
        members = [item for item in instrument.items if membership.get(item.key) == scale.key]
        if not members:
            problems.add(("scales", scale_index), f"scale {scale.key!r} has no items")
        for item in members:
            if not item.is_rating:
                problems.add(
                    ("items", instrument.items.index(item), "scale"),
                    f"a {item.type} item cannot be part of a scale; only likert, semantic_differential and "
                    "slider items are scored",
                )
        ranges = {_range_or_none(item) for item in members if item.is_rating}
        if len(ranges) > 1:
            shown = ", ".join(f"{low}-{high}" for low, high in sorted(r for r in ranges if r is not None))
            problems.add(
                ("scales", scale_index), f"wrong points: the items of scale {scale.key!r} mix ranges {shown}"
            )
    if instrument.scoring == "none":
        return
    for index, item in enumerate(instrument.items):
        if item.is_rating and item.key not in membership:
            problems.add(
                ("items", index),
                f"item {item.key!r} is in no scale; with scoring '{instrument.scoring}' every rating item "
                "must belong to one (set its 'scale')",
            )


def _range_or_none(item: Item) -> tuple[float, float] | None:
    if item.type in POINT_TYPES:
        return None if item.points is None else (1, item.points)
    return None if item.min is None or item.max is None else (item.min, item.max)


def _check_scoring_rule(instrument: Instrument, membership: dict[str, str], problems: Problems) -> None:
    rule = instrument.scoring
    if rule in {"mean", "sus", "tlx_raw", "tlx_weighted"} and not instrument.scales:
        problems.add(("scales",), f"scoring '{rule}' needs at least one scale")
    if rule == "sus":
        _check_sus(instrument, problems)
    elif rule in {"tlx_raw", "tlx_weighted"}:
        _check_tlx(instrument, problems)
        if rule == "tlx_weighted":
            _check_tlx_comparisons(instrument, problems)


def _check_sus(instrument: Instrument, problems: Problems) -> None:
    ratings = [(index, item) for index, item in enumerate(instrument.items) if item.is_rating]
    if len(ratings) != SUS_ITEM_COUNT:
        problems.add(
            ("items",), f"scoring 'sus' needs exactly {SUS_ITEM_COUNT} rating items, found {len(ratings)}"
        )
        return
    for position, (index, item) in enumerate(ratings, start=1):
        if item.type != "likert" or item.points != SUS_POINTS:
            problems.add(
                ("items", index, "points"), f"wrong points: SUS items are {SUS_POINTS}-point likert items"
            )
        # The SUS formula scores odd items x - 1 and even items 5 - x: the even items are reverse-keyed.
        should_reverse = position % 2 == 0
        if item.reverse != should_reverse:
            problems.add(
                ("items", index, "reverse"),
                f"SUS item {position} must have reverse: {str(should_reverse).lower()} (even items are "
                "negatively worded)",
            )


def _check_tlx(instrument: Instrument, problems: Problems) -> None:
    sliders = {
        item.key: (index, item) for index, item in enumerate(instrument.items) if item.type == "slider"
    }
    if set(sliders) != set(TLX_DIMENSIONS):
        problems.add(
            ("items",),
            f"scoring '{instrument.scoring}' needs six slider items keyed {', '.join(TLX_DIMENSIONS)}; "
            f"found sliders: {', '.join(sliders) or '(none)'}",
        )
    for index, item in sliders.values():
        if (item.min, item.max) != (0, 100):
            problems.add(("items", index), f"TLX ratings run 0-100; {item.key!r} runs {item.min}-{item.max}")


def _check_tlx_comparisons(instrument: Instrument, problems: Problems) -> None:
    wanted = {frozenset(pair) for pair in itertools.combinations(TLX_DIMENSIONS, 2)}
    seen: set[frozenset[str]] = set()
    for index, item in enumerate(instrument.items):
        if item.type != "choice":
            continue
        pair = frozenset(str(choice.value) for choice in item.choices or ())
        if pair not in wanted:
            problems.add(
                ("items", index, "choices"),
                "a weighted-TLX comparison offers exactly two dimensions as choice values "
                f"({', '.join(TLX_DIMENSIONS)})",
            )
        elif pair in seen:
            problems.add(("items", index, "choices"), f"pair {' / '.join(sorted(pair))} is compared twice")
        seen.add(pair)
    for pair in sorted(wanted - seen, key=sorted):
        problems.add(
            ("items",), f"missing pairwise comparison {' / '.join(sorted(pair))} (weighted TLX needs all 15)"
        )
