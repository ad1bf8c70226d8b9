"""Jinja2 pages: one environment, and a render() that gives every template the user and CSRF token."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import Request
from fastapi.templating import Jinja2Templates
from starlette.responses import JSONResponse, Response

TEMPLATES_DIR = Path(__file__).resolve().parent / "templates"
templates = Jinja2Templates(directory=TEMPLATES_DIR)


def render(request: Request, name: str, *, status_code: int = 200, **context: Any) -> Response:
    from study_app.auth.dependencies import csrf_token

    context.setdefault("user", getattr(request.state, "user", None))
    # What the user may do in the study the page is about (studies.dependencies sets it), or None.
    context.setdefault("access", getattr(request.state, "study_access", None))
    context["csrf_token"] = csrf_token(request)
    return templates.TemplateResponse(request, name, context, status_code=status_code)


def wants_html(request: Request) -> bool:
    """A browser asking for a page (not the JSON API): errors are shown as the app's error page."""
    return not request.url.path.startswith("/api/") and "text/html" in request.headers.get("accept", "")


def error_response(request: Request, status: int, message: str) -> Response:
    """An error as the error page for a browser, else as JSON `{"detail": message}`."""
    if wants_html(request):
        return render(request, "error.html", status_code=status, status=status, message=message)
    return JSONResponse({"detail": message}, status_code=status)
