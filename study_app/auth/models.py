from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, String
from sqlalchemy.orm import Mapped, mapped_column

from study_app.clock import utcnow
from study_app.db import Base

ROLES = ("admin", "experimenter", "analyst")


class Experimenter(Base):
    __tablename__ = "experimenter"

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))
    active: Mapped[bool] = mapped_column(default=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_login_at: Mapped[datetime | None]


class LoginSession(Base):
    """One console login. The browser's signed cookie holds a random token; only its SHA-256 is
    stored, so a copy of the database cannot be replayed as a login. Logout, a password change or
    disabling the account sets `revoked_at`, which ends the login at once (the cookie alone is not
    enough to stay logged in)."""

    __tablename__ = "login_session"

    id: Mapped[int] = mapped_column(primary_key=True)
    experimenter_id: Mapped[int] = mapped_column(ForeignKey("experimenter.id", ondelete="CASCADE"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_seen_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None]
    # Why it ended: logout, password, disabled, reset (kept for the account page and for audits).
    revoked_reason: Mapped[str | None] = mapped_column(String(32))
    client: Mapped[str | None] = mapped_column(String(64))
