"""Security headers on every response, and the OpenAPI pages for logged-in users only.
(tests/e2e/test_csp.py checks in Chromium that the pages break none of the policy.)"""

from __future__ import annotations

from fastapi.testclient import TestClient

from study_app.http_limits import content_security_policy


def _directives(policy: str) -> dict[str, str]:
    return {part.split(" ", 1)[0]: part.split(" ", 1)[1] for part in policy.split("; ")}


def test_every_kind_of_response_has_the_headers(client: TestClient) -> None:
    for path in ("/login", "/static/app.css", "/t", "/api/tablet/state", "/no-such-page", "/remote", "/camera"):
        response = client.get(path, follow_redirects=False)
        assert response.headers["x-content-type-options"] == "nosniff", path
        assert response.headers["referrer-policy"] == "no-referrer", path
        assert response.headers["x-frame-options"] == "DENY", path
        policy = _directives(response.headers["content-security-policy"])
        assert policy["script-src"] == "'self'" and policy["style-src"] == "'self'", path
        assert policy["frame-ancestors"] == "'none'" and policy["object-src"] == "'none'", path
        assert policy["base-uri"] == "'none'" and policy["form-action"] == "'self'", path
        assert "unsafe" not in response.headers["content-security-policy"], path


def test_the_policy_names_the_sockets_and_the_viser_view_of_the_host_used() -> None:
    policy = _directives(content_security_policy("lab-laptop.local:8000", viser_port=8081))
    assert policy["connect-src"] == "'self' ws://lab-laptop.local:8000 wss://lab-laptop.local:8000"
    assert policy["frame-src"] == "'self' http://lab-laptop.local:8081"
    assert policy["img-src"] == "'self' data: blob:"
    assert _directives(content_security_policy("[::1]:8000", viser_port=None))["frame-src"] == "'self'"
    # A Host header that is not a host name is never written into the policy.
    injected = content_security_policy("evil; script-src *", viser_port=8081)
    assert "evil" not in injected and _directives(injected)["script-src"] == "'self'"


def test_openapi_and_its_pages_are_for_logged_in_users_only(client: TestClient, logged_in) -> None:  # type: ignore[no-untyped-def]
    anonymous = TestClient(client.app)
    assert anonymous.get("/api/openapi.json").status_code == 401
    for page in ("/api/docs", "/api/redoc"):  # under /api/: the app's JSON 401, as for every API route
        response = anonymous.get(page, headers={"Accept": "text/html"}, follow_redirects=False)
        assert response.status_code == 401 and response.json() == {"detail": "Log in first."}
    console, _ = logged_in
    schema = console.get("/api/openapi.json")
    assert schema.status_code == 200 and "/api/tablet/state" in schema.json()["paths"]
    assert "/api/openapi.json" not in schema.json()["paths"]
    docs = console.get("/api/docs")
    assert docs.status_code == 200 and "/api/openapi.json" in docs.text
    assert "swagger" in docs.text.lower()
    assert console.get("/api/redoc").status_code == 200


def test_the_report_view_has_its_own_sandboxed_policy(logged_in) -> None:  # type: ignore[no-untyped-def]
    console, csrf = logged_in
    console.post("/studies", data={"preset": "paper", "slug": "", "title": "", "csrf_token": csrf})
    studies = console.get("/studies").text
    import re

    slug = re.search(r'href="/studies/([a-z0-9-]+)"', studies)
    assert slug, "a study was created"
    response = console.get(f"/studies/{slug.group(1)}/report/view")
    # Too few answers yet: a clear 409; either way the policy is the sandboxed one or the app's.
    policy = response.headers["content-security-policy"]
    if response.status_code == 200:
        assert "sandbox" in policy and "script-src" not in policy
        assert response.headers["x-frame-options"] == "SAMEORIGIN"
    else:
        assert response.status_code == 409 and "script-src 'self'" in policy
