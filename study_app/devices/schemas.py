"""Request bodies of the pairing endpoints."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class PairRequest(BaseModel):
    """`{"kind": "tablet", "pairing_code": "123 456"}`: pair the device page showing that code."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["tablet", "remote", "camera"]
    pairing_code: str = Field(min_length=1, max_length=32)
