from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from study_app.clock import utcnow
from study_app.db import Base


class Response(Base):
    """One instrument filled by one participant at one moment (after block N, or at the end)."""

    __tablename__ = "response"
    __table_args__ = (UniqueConstraint("participant_id", "moment", "instrument_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participant.id", ondelete="CASCADE"))
    block_id: Mapped[int | None] = mapped_column(ForeignKey("block.id", ondelete="CASCADE"))
    # "block-<period>" or "end": a string so that uniqueness also holds for end-of-study responses.
    moment: Mapped[str] = mapped_column(String(32))
    instrument_id: Mapped[str] = mapped_column(String(64))
    instrument_version: Mapped[str] = mapped_column(String(32))
    language: Mapped[str] = mapped_column(String(8), default="en")
    # Client-generated: submitting twice with the same id stores one response.
    submission_id: Mapped[str | None] = mapped_column(String(64), unique=True)
    status: Mapped[str] = mapped_column(String(16), default="open")  # open | submitted
    opened_at: Mapped[datetime] = mapped_column(default=utcnow)
    submitted_at: Mapped[datetime | None]
    device_id: Mapped[int | None] = mapped_column(ForeignKey("device_pairing.id", ondelete="SET NULL"))

    answers: Mapped[list[Answer]] = relationship(
        back_populates="response", order_by="Answer.id", cascade="all, delete-orphan"
    )


class Answer(Base):
    __tablename__ = "answer"
    __table_args__ = (UniqueConstraint("response_id", "item_key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    response_id: Mapped[int] = mapped_column(ForeignKey("response.id", ondelete="CASCADE"))
    item_key: Mapped[str] = mapped_column(String(64))
    value: Mapped[dict[str, Any]]  # {"v": <number or text>}: JSON keeps the type the instrument gave
    first_answered_at: Mapped[datetime] = mapped_column(default=utcnow)
    answered_at: Mapped[datetime] = mapped_column(default=utcnow)
    change_count: Mapped[int] = mapped_column(default=0)

    response: Mapped[Response] = relationship(back_populates="answers")

