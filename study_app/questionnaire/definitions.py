"""Questionnaire instrument definitions: the YAML format, its validation and the `Instrument` helpers.

An instrument is data (a YAML file), validated here with Pydantic. Every problem is reported with the
file, the line and what is wrong, e.g.::

    kirby_hri.yaml:41: items[6] 'sec_safe'.scale: unknown scale 'securty'; declared scales: ...

Field-level problems (a wrong type, a missing field, a misspelt key) come from Pydantic; problems that
need the whole definition (translations, scales, scoring rule) come from `Instrument`'s own checks,
which name the exact location they concern so that it can be mapped back to a line.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationError,
    model_validator,
)

from study_app.yamlfile import line_at, parse_yaml_with_lines

ItemType = Literal["likert", "semantic_differential", "slider", "choice", "number", "text"]
ScoringRule = Literal["mean", "sus", "tlx_raw", "tlx_weighted", "none"]
Pole = Literal["left", "right"]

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

Key = Annotated[str, StringConstraints(pattern=r"^[a-z][a-z0-9_]*$", max_length=40)]
LangCode = Annotated[str, StringConstraints(pattern=r"^[a-z]{2,3}(-[A-Za-z0-9]{2,8})?$")]
NonEmptyText = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1)]
ChoiceCode = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_]+$", max_length=40)]
Doi = Annotated[str, StringConstraints(pattern=r"^10\.\d{4,9}/\S+$")]


def _int_if_whole(value: float) -> float:
    # YAML "100" and "100.0" should both read back as 100, so that ranges print and compare cleanly.
    return int(value) if float(value).is_integer() else value


Number = Annotated[float, Field(allow_inf_nan=False), AfterValidator(_int_if_whole)]
# Text in every declared language, e.g. {"en": "How safe ...", "es": "...", "ca": "..."}.
Localized = dict[LangCode, NonEmptyText]
Location = tuple[str | int, ...]


class DefinitionProblems(ValueError):
    """Raised inside validators: problems at locations relative to the model being validated."""

    def __init__(self, problems: Sequence[tuple[Location, str]]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(message for _, message in self.problems))


@dataclass(frozen=True)
class Problem:
    source: str
    line: int | None
    location: str
    message: str

    def __str__(self) -> str:
        where = f"{self.source}:{self.line}" if self.line else self.source
        return f"{where}: {self.location}: {self.message}" if self.location else f"{where}: {self.message}"


class DefinitionError(ValueError):
    """An instrument definition that cannot be used; `problems` lists every problem found."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(str(problem) for problem in self.problems))


class _Problems:
    """Collects (location, message) pairs so that one validation pass reports everything it finds."""

    def __init__(self) -> None:
        self.found: list[tuple[Location, str]] = []

    def add(self, location: Location, message: str) -> None:
        self.found.append((location, message))

    def raise_if_any(self) -> None:
        if self.found:
            raise DefinitionProblems(self.found)


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Citation(_Frozen):
    reference: NonEmptyText  # the full reference, in APA style
    doi: Doi | None = None
    url: str | None = None
    note: str | None = None  # what was checked against the source, and what could not be


class Anchors(_Frozen):
    """Labels of the answer positions in one language: the two poles, or every point where published."""

    left: NonEmptyText | None = None
    right: NonEmptyText | None = None
    labels: tuple[NonEmptyText, ...] | None = None

    @model_validator(mode="after")
    def _poles_or_labels(self) -> Anchors:
        problems = _Problems()
        if self.labels is not None and (self.left is not None or self.right is not None):
            problems.add((), "give either 'labels' (every point) or 'left'/'right' (the poles), not both")
        if self.labels is None and (self.left is None or self.right is None):
            problems.add((), "give both 'left' and 'right', or 'labels' for every point")
        problems.raise_if_any()
        return self

    @property
    def low(self) -> str:
        """The label of the lowest (leftmost) position."""
        return self.labels[0] if self.labels else str(self.left)

    @property
    def high(self) -> str:
        """The label of the highest (rightmost) position."""
        return self.labels[-1] if self.labels else str(self.right)


class Choice(_Frozen):
    value: int | ChoiceCode  # what is stored; integers export to REDCap as they are
    label: Localized


class Item(_Frozen):
    """One question. Which fields apply depends on `type` (checked in `_fields_fit_type`)."""

    key: Key
    type: ItemType
    text: Localized | None = None  # optional only for semantic differentials, whose poles are the item
    title: Localized | None = None  # a short name shown above the text (e.g. "Mental Demand")
    section: Localized | None = None  # a heading or changed instruction shown before this item
    points: int | None = Field(default=None, ge=2, le=11)  # likert / semantic_differential: 1..points
    min: Number | None = None  # slider / number
    max: Number | None = None
    step: Number | None = Field(default=None, gt=0)
    anchors: dict[LangCode, Anchors] | None = None
    choices: tuple[Choice, ...] | None = None
    max_length: int | None = Field(default=None, ge=1, le=10_000)  # text
    scale: Key | None = None
    reverse: bool = False  # reverse-keyed: a high raw answer means less of the scale's quality
    high_pole: Pole | None = None  # semantic differentials: which pole is "more" of the scale's quality
    required: bool = True
    note: str | None = None  # provenance of this item's wording, anchors or keying

    @model_validator(mode="after")
    def _fields_fit_type(self) -> Item:
        problems = _Problems()
        _check_fields_for_type(self, problems)
        problems.raise_if_any()
        return self

    @property
    def is_rating(self) -> bool:
        return self.type in RATING_TYPES


_FIELDS_BY_TYPE: dict[str, frozenset[str]] = {
    "likert": frozenset({"points", "anchors", "reverse"}),
    "semantic_differential": frozenset({"points", "anchors", "reverse", "high_pole"}),
    "slider": frozenset({"min", "max", "step", "anchors", "reverse"}),
    "number": frozenset({"min", "max", "step"}),
    "choice": frozenset({"choices"}),
    "text": frozenset({"max_length"}),
}
_TYPE_SPECIFIC_FIELDS = frozenset().union(*_FIELDS_BY_TYPE.values())


def _check_fields_for_type(item: Item, problems: _Problems) -> None:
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


def _check_points(item: Item, problems: _Problems) -> None:
    if item.points is None:
        problems.add(("points",), f"a {item.type} item needs 'points' (how many answer positions, 2-11)")
        return
    for lang, anchors in (item.anchors or {}).items():
        if anchors.labels is not None and len(anchors.labels) != item.points:
            problems.add(
                ("anchors", lang, "labels"),
                f"wrong points: {len(anchors.labels)} labels for a {item.points}-point item",
            )


def _check_poles(item: Item, problems: _Problems) -> None:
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


def _check_numeric_range(item: Item, problems: _Problems) -> None:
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


def _check_choices(item: Item, problems: _Problems) -> None:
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


class Scale(_Frozen):
    key: Key
    label: Localized
    # The scale's items. May be left out: then the items that name this scale in their `scale` field.
    items: tuple[Key, ...] = ()


class Instrument(_Frozen):
    """A validated questionnaire definition, with the helpers the tablet, export and analysis use."""

    id: Key
    version: Annotated[str, StringConstraints(pattern=r"^[0-9A-Za-z][0-9A-Za-z.\-]*$", max_length=32)]
    title: Localized
    citation: Citation
    see_also: tuple[Citation, ...] = ()
    languages: tuple[LangCode, ...] = Field(min_length=1)
    instructions: Localized
    # Declares how many points every likert / semantic-differential item has; an item that differs is
    # refused (a typo'd "points: 5" in a 7-point instrument would silently distort every scale score).
    points: int | None = Field(default=None, ge=2, le=11)
    items: tuple[Item, ...] = Field(min_length=1)
    scales: tuple[Scale, ...] = ()
    scoring: ScoringRule
    notes: str | None = None  # provenance: translations, what was verified and what was not

    @model_validator(mode="after")
    def _consistent(self) -> Instrument:
        problems = _Problems()
        _check_languages(self, problems)
        _check_unique_keys(self, problems)
        _check_declared_points(self, problems)
        membership = _check_scales(self, problems)
        _check_scale_coverage(self, membership, problems)
        _check_scoring_rule(self, membership, problems)
        problems.raise_if_any()
        return self

    # ----------------------------------------------------------------- helpers used by the rest of the app

    @property
    def items_in_order(self) -> tuple[Item, ...]:
        """The items in the order the definition gives them (the published order)."""
        return self.items

    @property
    def default_language(self) -> str:
        return self.languages[0]

    @property
    def item_keys(self) -> tuple[str, ...]:
        return tuple(item.key for item in self.items)

    def item(self, item_key: str) -> Item:
        for item in self.items:
            if item.key == item_key:
                return item
        raise ValueError(
            f"instrument {self.id!r} has no item {item_key!r}; its items are: {', '.join(self.item_keys)}"
        )

    def scale(self, scale_key: str) -> Scale:
        for scale in self.scales:
            if scale.key == scale_key:
                return scale
        known = ", ".join(scale.key for scale in self.scales) or "(none)"
        raise ValueError(f"instrument {self.id!r} has no scale {scale_key!r}; its scales are: {known}")

    def scale_of(self, item_key: str) -> str | None:
        """The key of the scale the item belongs to, or None for an item outside every scale."""
        self.item(item_key)
        return _scale_membership(self).get(item_key)

    def scale_items(self, scale_key: str) -> tuple[Item, ...]:
        """The items of one scale, in questionnaire order."""
        self.scale(scale_key)
        membership = _scale_membership(self)
        return tuple(item for item in self.items if membership.get(item.key) == scale_key)

    def reverse_keyed_items(self) -> tuple[Item, ...]:
        """Items whose raw answer must be reversed (low + high - value) before scale scores."""
        return tuple(item for item in self.items if item.reverse)

    def rating_items(self) -> tuple[Item, ...]:
        return tuple(item for item in self.items if item.is_rating)

    def point_range(self, item: Item | str) -> tuple[float, float]:
        """The lowest and highest answer an item accepts: (1, points) or (min, max)."""
        item = self._as_item(item)
        if item.type in POINT_TYPES and item.points is not None:
            return (1, item.points)
        if item.type in {"slider", "number"} and item.min is not None and item.max is not None:
            return (item.min, item.max)
        raise ValueError(f"item {item.key!r} ({item.type}) has no bounded numeric range")

    def text(self, item: Item | str, lang: str | None = None) -> str:
        """The item's question in one language; for a bare semantic differential, "Left pole – Right pole"."""
        item = self._as_item(item)
        lang = self._language(lang)
        if item.text is not None:
            return item.text[lang]
        anchors = self.anchors(item, lang)
        if anchors is None:  # unreachable for a validated instrument; kept for type narrowing
            raise ValueError(f"item {item.key!r} has neither text nor anchors")
        return f"{anchors.low} – {anchors.high}"

    def anchors(self, item: Item | str, lang: str | None = None) -> Anchors | None:
        item = self._as_item(item)
        return None if item.anchors is None else item.anchors[self._language(lang)]

    def choice_label(self, item: Item | str, value: int | str, lang: str | None = None) -> str:
        item = self._as_item(item)
        for choice in item.choices or ():
            if str(choice.value) == str(value):
                return choice.label[self._language(lang)]
        raise ValueError(f"{value!r} is not a choice of item {item.key!r}")

    def _as_item(self, item: Item | str) -> Item:
        return self.item(item) if isinstance(item, str) else item

    def _language(self, lang: str | None) -> str:
        if lang is None:
            return self.default_language
        if lang not in self.languages:
            raise ValueError(
                f"instrument {self.id!r} has no {lang!r} texts; languages: {', '.join(self.languages)}"
            )
        return lang


# --------------------------------------------------------------------------- whole-definition checks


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


def _check_languages(instrument: Instrument, problems: _Problems) -> None:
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


def _check_unique_keys(instrument: Instrument, problems: _Problems) -> None:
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


def _check_declared_points(instrument: Instrument, problems: _Problems) -> None:
    if instrument.points is None:
        return
    for index, item in enumerate(instrument.items):
        if item.type in POINT_TYPES and item.points is not None and item.points != instrument.points:
            problems.add(
                ("items", index, "points"),
                f"wrong points: {item.points}, but the instrument declares {instrument.points}-point items",
            )


def _scale_membership(instrument: Instrument) -> dict[str, str]:
    """item key -> scale key, from the scales' item lists and the items' own `scale` fields."""
    membership: dict[str, str] = {}
    for scale in instrument.scales:
        for key in scale.items:
            membership.setdefault(key, scale.key)
    for item in instrument.items:
        if item.scale is not None:
            membership.setdefault(item.key, item.scale)
    return membership


def _check_scales(instrument: Instrument, problems: _Problems) -> dict[str, str]:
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
    return {key: scale for key, scale in _scale_membership(instrument).items() if scale in scale_keys}


def _check_scale_coverage(instrument: Instrument, membership: dict[str, str], problems: _Problems) -> None:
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


def _check_scoring_rule(instrument: Instrument, membership: dict[str, str], problems: _Problems) -> None:
    rule = instrument.scoring
    if rule in {"mean", "sus", "tlx_raw", "tlx_weighted"} and not instrument.scales:
        problems.add(("scales",), f"scoring '{rule}' needs at least one scale")
    if rule == "sus":
        _check_sus(instrument, problems)
    elif rule in {"tlx_raw", "tlx_weighted"}:
        _check_tlx(instrument, problems)
        if rule == "tlx_weighted":
            _check_tlx_comparisons(instrument, problems)


def _check_sus(instrument: Instrument, problems: _Problems) -> None:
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


def _check_tlx(instrument: Instrument, problems: _Problems) -> None:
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


def _check_tlx_comparisons(instrument: Instrument, problems: _Problems) -> None:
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


def _describe_location(data: Any, location: Location) -> str:
    """items[3] 'sec_safe'.scale: indexes into lists, plus the item's key where it has one."""
    text = ""
    node = data
    for part in location:
        if isinstance(part, int):
            text += f"[{part}]"
            node = node[part] if isinstance(node, list) and 0 <= part < len(node) else None
            if isinstance(node, dict) and isinstance(node.get("key"), str):
                text += f" {node['key']!r}"
        else:
            text += f".{part}" if text else str(part)
            node = node.get(part) if isinstance(node, dict) else None
    return text


def _pydantic_message(error: Mapping[str, Any]) -> str:
    kind, location = error["type"], error["loc"]
    if kind == "missing":
        return f"required field '{location[-1]}' is missing"
    if kind == "extra_forbidden":
        return f"unknown field '{location[-1]}' (check its spelling; see docs/instruments.md for the format)"
    message = str(error["msg"])
    given = error.get("input")
    if isinstance(given, str | int | float | bool) or given is None:
        message += f" (got {given!r})"
    return message


def _problems_from(exc: ValidationError, data: Any, source: str) -> list[Problem]:
    problems: list[Problem] = []
    for error in exc.errors():
        base: Location = tuple(error["loc"])
        located = error.get("ctx", {}).get("error")
        if isinstance(located, DefinitionProblems):
            pairs = [((*base, *sub), message) for sub, message in located.problems]
        else:
            pairs = [(base, _pydantic_message(error))]
        for location, message in pairs:
            problems.append(
                Problem(source, line_at(data, location), _describe_location(data, location), message)
            )
    return problems


def parse_instrument(text: str, *, source: str = "<string>") -> Instrument:
    """Parse and validate one instrument definition; raise DefinitionError naming the lines at fault."""
    try:
        data = parse_yaml_with_lines(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        detail = " ".join(part for part in (exc.context, exc.problem) if part)
        raise DefinitionError(
            [Problem(source, mark.line + 1 if mark else None, "", f"invalid YAML: {detail}")]
        ) from exc
    except yaml.YAMLError as exc:
        raise DefinitionError([Problem(source, None, "", f"YAML error: {exc}")]) from exc
    return instrument_from_data(data, source=source)


def instrument_from_data(data: Any, *, source: str = "<data>") -> Instrument:
    """Validate already-parsed data (from YAML or JSON); lines are reported when `data` came from YAML."""
    if not isinstance(data, dict):
        got = "an empty document" if data is None else _kind_of(data)
        raise DefinitionError(
            [Problem(source, getattr(data, "line", 1), "", f"expected a mapping of fields, got {got}")]
        )
    try:
        return Instrument.model_validate(data)
    except ValidationError as exc:
        raise DefinitionError(_problems_from(exc, data, source)) from exc


def _kind_of(data: Any) -> str:
    if isinstance(data, list):
        return "a list"
    return "text" if isinstance(data, str) else f"a {type(data).__name__}"


def load_instrument(path: str | Path) -> Instrument:
    """Load an instrument definition from a YAML file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DefinitionError(
            [Problem(str(path), None, "", f"cannot read the file: {exc.strerror}")]
        ) from exc
    return parse_instrument(text, source=str(path))
