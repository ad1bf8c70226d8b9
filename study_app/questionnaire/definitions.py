"""Questionnaire instrument definitions: the YAML format, its validation and the `Instrument` helpers.

An instrument is data (a YAML file), validated here with Pydantic. Every problem is reported with the
file, the line and what is wrong, e.g.::

    kirby_hri.yaml:41: items[6] 'sec_safe'.scale: unknown scale 'securty'; declared scales: ...

Field-level problems (a wrong type, a missing field, a misspelt key) come from Pydantic; the rules
beyond the fields' shape (which fields fit an item type, translations, scales, the SUS and TLX
scoring rules) are in `rules.py`, and name the exact location they concern so that it can be mapped
back to a line. YAML syntax errors come through `study_app.yamlfile`, as for study designs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationError,
    model_validator,
)

from study_app.questionnaire import rules
from study_app.questionnaire.rules import POINT_TYPES, RATING_TYPES, DefinitionProblems, Location
from study_app.yamlfile import YamlError, line_at, pydantic_message, read_yaml

ItemType = Literal["likert", "semantic_differential", "slider", "choice", "number", "text"]
ScoringRule = Literal["mean", "sus", "tlx_raw", "tlx_weighted", "none"]
Pole = Literal["left", "right"]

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
        problems = rules.Problems()
        rules.check_anchors(self, problems)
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
        problems = rules.Problems()
        rules.check_item(self, problems)
        problems.raise_if_any()
        return self

    @property
    def is_rating(self) -> bool:
        return self.type in RATING_TYPES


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
        problems = rules.Problems()
        rules.check_instrument(self, problems)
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
        return rules.scale_membership(self).get(item_key)

    def scale_items(self, scale_key: str) -> tuple[Item, ...]:
        """The items of one scale, in questionnaire order."""
        self.scale(scale_key)
        membership = rules.scale_membership(self)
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
    return pydantic_message(error, unknown_field_hint="check its spelling; see docs/instruments.md for the format")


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
        data = read_yaml(text, filename=source)
    except YamlError as exc:
        raise DefinitionError([Problem(source, exc.line, "", f"invalid YAML: {exc.message}")]) from exc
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
