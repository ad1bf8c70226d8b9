"""Export an instrument as a REDCap data dictionary (CSV), so that a lab can move it into REDCap.

One row per field, in REDCap's 18 standard columns. Mapping:

- likert, semantic_differential, choice -> ``radio`` with choices ``1, Label | 2, 2 | ...``; runs of adjacent
  likert items with identical choices become a Likert grid (one Matrix Group Name);
- slider -> ``slider`` with labels ``Left | | Right``, its range in Text Validation Min / Max and the number
  shown (``number`` in the "Show Slider Number" column);
- number -> ``text`` validated as ``integer`` or ``number`` with its min / max;
- text -> ``text``, with ``@CHARLIMIT`` in the annotation when the item limits its length.

Scale membership and reverse keying go into Field Annotation, which REDCap keeps but never shows.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from dataclasses import dataclass, field

from study_app.questionnaire.definitions import Instrument, Item
from study_app.questionnaire.rules import POINT_TYPES

REDCAP_COLUMNS: tuple[str, ...] = (
    "Variable / Field Name",
    "Form Name",
    "Section Header",
    "Field Type",
    "Field Label",
    "Choices, Calculations, OR Slider Labels",
    "Field Note",
    "Text Validation Type OR Show Slider Number",
    "Text Validation Min",
    "Text Validation Max",
    "Identifier?",
    "Branching Logic (Show field only if...)",
    "Required Field?",
    "Custom Alignment",
    "Question Number (surveys only)",
    "Matrix Group Name",
    "Matrix Ranking?",
    "Field Annotation",
)
# REDCap variable names: lowercase letters, digits and underscores, starting with a letter, at most 100.
_MAX_NAME_LENGTH = 100


@dataclass
class _Field:
    name: str
    field_type: str
    label: str
    section: str = ""
    choices: str = ""
    note: str = ""
    validation: str = ""
    minimum: str = ""
    maximum: str = ""
    required: bool = False
    alignment: str = ""
    matrix: str = ""
    annotation: list[str] = field(default_factory=list)

    def row(self, form: str) -> list[str]:
        return [
            self.name,
            form,
            self.section,
            self.field_type,
            self.label,
            self.choices,
            self.note,
            self.validation,
            self.minimum,
            self.maximum,
            "",  # Identifier?: nothing here identifies a person (participants are codes)
            "",  # Branching Logic
            "y" if self.required else "",
            self.alignment,
            "",  # Question Number
            self.matrix,
            "",  # Matrix Ranking?
            " ".join(self.annotation),
        ]


def to_redcap_dictionary(
    instrument: Instrument,
    lang: str = "en",
    *,
    record_id_field: str | None = "record_id",
    prefix: str | None = None,
) -> str:
    """The instrument as a REDCap data dictionary CSV (header row plus one row per field).

    `record_id_field` adds the record identifier REDCap needs as the project's first field (None leaves it
    out, e.g. to paste the rows into an existing dictionary). Field names are ``<prefix>_<item key>``,
    the prefix defaulting to the instrument id so that several instruments can share one project.
    """
    if lang not in instrument.languages:
        languages = ", ".join(instrument.languages)
        raise ValueError(f"instrument {instrument.id!r} has no {lang!r} texts; languages: {languages}")
    prefix = instrument.id if prefix is None else prefix
    fields = [_item_field(instrument, item, lang, prefix) for item in instrument.items]
    if fields:
        fields[0].section = "\n\n".join(
            part for part in (instrument.instructions[lang], fields[0].section) if part
        )
    _group_likert_grids(instrument, fields, prefix)
    if record_id_field is not None:
        fields.insert(0, _Field(name=record_id_field, field_type="text", label="Record ID"))
    for entry in fields:
        _check_name(entry.name)
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(REDCAP_COLUMNS)
    writer.writerows(entry.row(instrument.id) for entry in fields)
    return buffer.getvalue()


def _item_field(instrument: Instrument, item: Item, lang: str, prefix: str) -> _Field:
    text = instrument.text(item, lang)
    label = f"{item.title[lang]}: {text}" if item.title else text
    entry = _Field(
        name=f"{prefix}_{item.key}" if prefix else item.key,
        field_type="radio",
        label=label,
        section=item.section[lang] if item.section else "",
        required=item.required,
    )
    scale = instrument.scale_of(item.key)
    if scale:
        entry.annotation.append(f"scale={scale}")
    if item.reverse:
        entry.annotation.append("reverse-keyed")
    if item.type in POINT_TYPES:
        entry.choices = _point_choices(instrument, item, lang)
        entry.alignment = "RH"  # answers side by side, as on the paper form
    elif item.type == "choice":
        entry.choices = " | ".join(
            f"{choice.value}, {_choice_text(choice.label[lang])}" for choice in item.choices or ()
        )
    elif item.type == "slider":
        _fill_slider(instrument, item, lang, entry)
    elif item.type == "number":
        _fill_number(item, entry)
    else:
        entry.field_type = "text"
        if item.max_length is not None:
            entry.annotation.append(f"@CHARLIMIT={item.max_length}")
    return entry


def _point_choices(instrument: Instrument, item: Item, lang: str) -> str:
    points = int(item.points or 0)
    anchors = instrument.anchors(item, lang)
    labels = [str(point) for point in range(1, points + 1)]
    if anchors is not None and anchors.labels:
        labels = list(anchors.labels)
    elif anchors is not None:
        labels[0], labels[-1] = anchors.low, anchors.high
    return " | ".join(f"{point}, {_choice_text(label)}" for point, label in enumerate(labels, start=1))


def _fill_slider(instrument: Instrument, item: Item, lang: str, entry: _Field) -> None:
    entry.field_type = "slider"
    anchors = instrument.anchors(item, lang)
    if anchors is not None:
        entry.choices = f"{_choice_text(anchors.low)} | | {_choice_text(anchors.high)}"
    entry.validation = "number"  # in a slider row this column means "show the number"
    entry.minimum, entry.maximum = _number_text(item.min), _number_text(item.max)
    if item.step is not None:
        # REDCap sliders have no step; say it, so that exported data can be checked against it.
        entry.note = f"{entry.minimum}-{entry.maximum} in steps of {_number_text(item.step)}"


def _fill_number(item: Item, entry: _Field) -> None:
    entry.field_type = "text"
    whole = all(value is None or float(value).is_integer() for value in (item.min, item.step))
    entry.validation = "integer" if whole and item.step is not None else "number"
    entry.minimum, entry.maximum = _number_text(item.min), _number_text(item.max)


def _group_likert_grids(instrument: Instrument, fields: list[_Field], prefix: str) -> None:
    """Give each run of two or more adjacent Likert items with identical choices one Matrix Group Name.

    REDCap draws a matrix from adjacent fields sharing a group name and identical choices; a section
    header inside a run would split it, so a header starts a new run.
    """
    for number, run in enumerate(_likert_runs(instrument, fields), start=1):
        name = f"{prefix}_grid{number}" if prefix else f"grid{number}"
        for entry in run:
            entry.matrix = name
            entry.alignment = ""  # alignment does not apply inside a matrix


def _likert_runs(instrument: Instrument, fields: list[_Field]) -> Iterator[list[_Field]]:
    run: list[_Field] = []
    for item, entry in zip(instrument.items, fields, strict=True):
        joins = item.type == "likert" and run and entry.choices == run[-1].choices and not entry.section
        if joins:
            run.append(entry)
            continue
        if len(run) > 1:
            yield run
        run = [entry] if item.type == "likert" else []
    if len(run) > 1:
        yield run


def _choice_text(label: str) -> str:
    # "|" separates choices in REDCap's syntax; there is no way to escape it.
    if "|" in label:
        raise ValueError(f"label {label!r} contains '|', which REDCap reads as a choice separator")
    return label


def _number_text(value: float | None) -> str:
    return "" if value is None else f"{value:g}"


def _check_name(name: str) -> None:
    if len(name) > _MAX_NAME_LENGTH:
        raise ValueError(
            f"REDCap field name {name!r} is longer than {_MAX_NAME_LENGTH} characters; use a shorter prefix"
        )
