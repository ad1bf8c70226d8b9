"""Request bodies of the tablet API and the instrument view the tablet renders."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from study_app.inputs import MAX_EPOCH_MS
from study_app.questionnaire.definitions import Instrument, Item

# Generated on the tablet from crypto.getRandomValues (randomUUID needs HTTPS, which a lab LAN may lack).
SUBMISSION_ID_PATTERN = r"^[A-Za-z0-9_-]{16,64}$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class AnswerIn(_Strict):
    """One answer as the participant gave it; `rev` counts the values given to this item (1 = first)."""

    value: int | float | str
    rev: int = Field(default=1, ge=1, le=100_000)
    # When the participant tapped, in the tablet's clock (ms since the epoch); queued answers keep it.
    # A clock reset to 1970 is accepted (the service keeps the server's time instead): refusing it
    # would make the tablet drop the answer. A time past 2100 is garbage and answered 422.
    answered_at_ms: int | None = Field(
        default=None, ge=0, le=MAX_EPOCH_MS, description="ms since 1970-01-01 UTC, before 2100-01-01"
    )


class SubmitIn(_Strict):
    submission_id: str = Field(pattern=SUBMISSION_ID_PATTERN)
    # The tablet's copy of every answer: anything a dropped request lost is stored before submitting.
    answers: dict[str, AnswerIn] = Field(default_factory=dict, max_length=500)


def _item_view(instrument: Instrument, item: Item, lang: str) -> dict[str, Any]:
    view: dict[str, Any] = {
        "key": item.key,
        "type": item.type,
        "text": instrument.text(item, lang),
        "required": item.required,
    }
    if item.title is not None:
        view["title"] = item.title[lang]
    if item.section is not None:
        view["section"] = item.section[lang]
    if item.points is not None:
        view["points"] = item.points
    for bound in ("min", "max", "step", "max_length"):
        if getattr(item, bound) is not None:
            view[bound] = getattr(item, bound)
    anchors = instrument.anchors(item, lang)
    if anchors is not None:
        view["anchors"] = {"low": anchors.low, "high": anchors.high, "labels": list(anchors.labels or [])}
    if item.choices:
        view["choices"] = [{"value": c.value, "label": c.label[lang]} for c in item.choices]
    return view


def instrument_view(instrument: Instrument, lang: str) -> dict[str, Any]:
    """What the tablet needs to show an instrument: texts in one language, no scales, keys or notes
    that could tell the participant what is measured."""
    return {
        "id": instrument.id,
        "version": instrument.version,
        "language": lang,
        "title": instrument.title[lang],
        "instructions": instrument.instructions[lang],
        "items": [_item_view(instrument, item, lang) for item in instrument.items],
    }
