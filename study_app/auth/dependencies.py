"""Who is asking (the login session, over HTTP or a WebSocket) and may they (roles, CSRF, origin)."""

from __future__ import annotations

import secrets
from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket, WebSocketException
from sqlalchemy.orm import Session

from study_app.auth.exceptions import LoginRequired
from study_app.auth.models import Experimenter
from study_app.auth.service import get_experimenter
from study_app.db import DbSession

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
CSRF_HEADER = "x-csrf-token"
CSRF_FIELD = "csrf_token"
# Experimenters and admins change study data (and drive the robot); analysts only read and export.
WRITER_ROLES = ("admin", "experimenter")


def csrf_token(request: Request) -> str:
    """The session's CSRF token, created on first use (templates put it in every form)."""
    token = request.session.get("csrf")
    if not token:
        token = secrets.token_urlsafe(32)
        request.session["csrf"] = token
    return token


async def verify_csrf(request: Request) -> None:
    """Every state-changing console request carries the session's token, in a header or a form field."""
    if request.method in SAFE_METHODS:
        return
    expected = request.session.get("csrf")
    sent = request.headers.get(CSRF_HEADER)
    content_type = request.headers.get("content-type", "")
    if sent is None and content_type.startswith(("application/x-www-form-urlencoded", "multipart/form-data")):
        # Starlette caches the parsed form on the request, so the endpoint can still read it.
        field = (await request.form()).get(CSRF_FIELD)
        sent = field if isinstance(field, str) else None
    if not expected or not sent or not secrets.compare_digest(expected, sent):
        raise HTTPException(
            status_code=403,
            detail="This form has expired or did not come from the console (missing CSRF token). "
            "Reload the page and try again.",
        )


def current_experimenter(request: Request, db: DbSession) -> Experimenter:
    user_id = request.session.get("uid")
    user = get_experimenter(db, experimenter_id=user_id) if isinstance(user_id, int) else None
    if user is None:
        request.session.pop("uid", None)
        raise LoginRequired()
    request.state.user = user
    return user


CurrentExperimenter = Annotated[Experimenter, Depends(current_experimenter)]


def require_role(*roles: str) -> Callable[[Experimenter], Experimenter]:
    def check(user: CurrentExperimenter) -> Experimenter:
        if user.role not in roles:
            raise HTTPException(
                status_code=403,
                detail=f"Your role ({user.role}) cannot do this; it needs one of: {', '.join(roles)}.",
            )
        return user

    return check


StudyWriter = Annotated[Experimenter, Depends(require_role(*WRITER_ROLES))]
Admin = Annotated[Experimenter, Depends(require_role("admin"))]
CsrfChecked = Depends(verify_csrf)


# ---------------------------------------------------------------- WebSockets


def same_origin(websocket: WebSocket) -> bool:
    """A browser's socket must come from a page of this server (a WebSocket has no CORS of its own)."""
    origin = websocket.headers.get("origin")
    if origin is None:  # not a browser (tests, tools): the session cookie and CSRF token still apply
        return True
    return origin.split("://", 1)[-1] == websocket.headers.get("host", "")


def websocket_user(websocket: WebSocket, db: Session, *, csrf: str | None) -> Experimenter | None:
    """The logged-in console user opening this socket, or None: not same-origin, no login session,
    or (unless `csrf` is None, for sockets that only receive nudges) not the session's CSRF token."""
    if not same_origin(websocket):
        return None
    session = websocket.session if "session" in websocket.scope else {}
    uid = session.get("uid")
    user = get_experimenter(db, experimenter_id=uid) if isinstance(uid, int) else None
    if user is None or csrf is None:
        return user
    expected = session.get("csrf")
    if not expected or not secrets.compare_digest(str(expected), csrf):
        return None
    return user


def current_websocket_user(websocket: WebSocket, csrf: str = "") -> Experimenter:
    """A console socket's user (its page passes the CSRF token as `?csrf=`); closes it with 4403
    before it is accepted otherwise. Sync: FastAPI runs it on a worker thread."""
    with websocket.app.state.session_factory() as db:
        user = websocket_user(websocket, db, csrf=csrf)
    if user is None:
        raise WebSocketException(code=4403, reason="log in to the console first")
    return user


WebSocketUser = Annotated[Experimenter, Depends(current_websocket_user)]
