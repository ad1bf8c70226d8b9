"""The OpenAPI schema and its Swagger UI and ReDoc pages, for logged-in console users only.

  GET /api/openapi.json   the schema (tools such as schemathesis use it with a login session)
  GET /api/docs           Swagger UI
  GET /api/redoc          ReDoc

FastAPI's own pages (docs_url, openapi_url) would be public, so create_app turns them off and this
router serves them behind the login. The two HTML pages load their scripts from FastAPI's default CDN
and start them with an inline script: they get their own, looser policy (the rest of the app keeps
the strict one, study_app.http_limits) and need a network that reaches the CDN; the schema does not.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse

from study_app.auth.dependencies import CurrentExperimenter

router = APIRouter(include_in_schema=False)

OPENAPI_URL = "/api/openapi.json"
DOCS_PAGE_POLICY = "; ".join([
    "default-src 'self'",
    "script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net",
    "style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net https://fonts.googleapis.com",
    "font-src 'self' https://fonts.gstatic.com",
    "img-src 'self' data: https://fastapi.tiangolo.com https://cdn.redoc.ly",
    "worker-src 'self' blob:",
    "frame-ancestors 'none'",
    "object-src 'none'",
    "base-uri 'none'",
    "form-action 'self'",
])


@router.get(OPENAPI_URL)
def openapi_schema(request: Request, user: CurrentExperimenter) -> JSONResponse:
    return JSONResponse(request.app.openapi())


@router.get("/api/docs")
def swagger_page(request: Request, user: CurrentExperimenter) -> HTMLResponse:
    page = get_swagger_ui_html(openapi_url=OPENAPI_URL, title=f"{request.app.title} · API")
    page.headers["Content-Security-Policy"] = DOCS_PAGE_POLICY
    return page


@router.get("/api/redoc")
def redoc_page(request: Request, user: CurrentExperimenter) -> HTMLResponse:
    page = get_redoc_html(openapi_url=OPENAPI_URL, title=f"{request.app.title} · API")
    page.headers["Content-Security-Policy"] = DOCS_PAGE_POLICY
    return page
