"""create_app(): the app factory. The lifespan opens the database and the per-process services."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.sessions import SessionMiddleware

from study_app.auth.exceptions import LoginRequired
from study_app.auth.router import router as auth_router
from study_app.auth.service import LoginThrottle
from study_app.config import Settings, get_settings
from study_app.db import make_engine, make_session_factory
from study_app.devices.router import router as devices_router
from study_app.live.manager import open_live
from study_app.live.router import router as live_router
from study_app.migrate import check_current
from study_app.questionnaire.router import router as questionnaire_router
from study_app.reports.router import router as reports_router
from study_app.studies.exceptions import ParticipantNotFound, StudyError, StudyNotFound
from study_app.studies.router import router as studies_router
from study_app.templating import render
from study_app.wizard.router import router as wizard_router
from study_app.wizard.runtime import open_runtime

STATIC_DIR = Path(__file__).resolve().parent / "static"


def _wants_html(request: Request) -> bool:
    return not request.url.path.startswith("/api/") and "text/html" in request.headers.get("accept", "")


def _error_response(request: Request, status: int, message: str) -> Response:
    if _wants_html(request):
        return render(request, "error.html", status_code=status, status=status, message=message)
    return JSONResponse({"detail": message}, status_code=status)


def _readable_validation_error(exc: RequestValidationError) -> str:
    parts = []
    for error in exc.errors():
        field = ".".join(str(p) for p in error.get("loc", ()) if p not in ("body", "query", "path", "form"))
        parts.append(f"{field or 'request'}: {error.get('msg')}")
    return "; ".join(parts) or "The request is not valid."


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(LoginRequired)
    async def login_required(request: Request, exc: LoginRequired) -> Response:
        if _wants_html(request) and request.method == "GET":
            return RedirectResponse(f"/login?next={request.url.path}", status_code=303)
        return JSONResponse({"detail": "Log in first."}, status_code=401)

    @app.exception_handler(StudyNotFound)
    @app.exception_handler(ParticipantNotFound)
    async def not_found(request: Request, exc: StudyError) -> Response:
        return _error_response(request, 404, str(exc))

    @app.exception_handler(StudyError)
    async def study_error(request: Request, exc: StudyError) -> Response:
        return _error_response(request, 400, str(exc))

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> Response:
        return _error_response(request, 422, _readable_validation_error(exc))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        message = "There is no such page." if exc.status_code == 404 else str(exc.detail)
        response = _error_response(request, exc.status_code, message)
        if exc.headers:
            response.headers.update(exc.headers)
        return response

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception) -> Response:
        # Logged with its traceback by uvicorn; the person sees a message, never a stack trace.
        import logging

        logging.getLogger("study_app").exception("unhandled error on %s", request.url.path)
        return _error_response(request, 500, "Something went wrong on the server; it has been logged.")


def create_app(settings: Settings | None = None, *, check_migrations: bool = True) -> FastAPI:
    settings = settings or get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    database_url = settings.resolved_database_url()
    if check_migrations:
        check_current(database_url)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        async with open_runtime(app), open_live(app):  # robot, event bus, socket hub, viser; camera pipeline
            yield
        app.state.engine.dispose()

    app = FastAPI(
        title="Study platform", lifespan=lifespan, docs_url="/api/docs", openapi_url="/api/openapi.json"
    )
    app.state.settings = settings
    app.state.engine = make_engine(database_url)
    app.state.session_factory = make_session_factory(app.state.engine)
    app.state.login_throttle = LoginThrottle(settings.login_max_failures, settings.login_window_s)
    app.add_middleware(
        SessionMiddleware,
        secret_key=settings.resolved_secret_key(),
        session_cookie="study_app_session",
        max_age=settings.session_max_age_s,
        same_site="strict",
        https_only=settings.secure_cookies,
    )
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.include_router(auth_router)
    app.include_router(studies_router)
    app.include_router(questionnaire_router)
    app.include_router(devices_router)
    app.include_router(wizard_router)
    app.include_router(reports_router)
    app.include_router(live_router)
    install_error_handlers(app)
    return app
