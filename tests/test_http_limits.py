"""Limits before parsing (study_app.http_limits.RequestGate), on a real uvicorn server.

Bodies are sent over a raw socket, streamed from one reused chunk, so the test never holds a large
body in memory and sees exactly when the server answers. The live server runs in this process
(tests/support.py), so this process's VmRSS is the server's memory.
"""

from __future__ import annotations

import json
import os
import select
import socket
import time
from pathlib import Path

import httpx
import pytest
from support import http_login, live_server_on, make_user

from study_app.http_limits import describe_bytes

MiB = 1024 * 1024
CHUNK = b"x" * (64 * 1024)


def rss_bytes(pid: int | None = None) -> int:
    for line in Path(f"/proc/{pid or os.getpid()}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS in /proc/<pid>/status")


def send_streamed(port: int, path: str, *, total: int, headers: dict[str, str], chunked: bool = False,
                  timeout_s: float = 30) -> tuple[int, dict[str, str], bytes, int, float]:
    """Send a `total`-byte body (or up to the server's answer), return (status, headers, body,
    bytes sent, seconds to the answer)."""
    head = [f"POST {path} HTTP/1.1", "Host: 127.0.0.1", *(f"{k}: {v}" for k, v in headers.items())]
    head.append("Transfer-Encoding: chunked" if chunked else f"Content-Length: {total}")
    sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
    started = time.monotonic()
    sent = 0
    try:
        sock.sendall(("\r\n".join(head) + "\r\n\r\n").encode())
        while sent < total:
            readable, _, _ = select.select([sock], [], [], 0)
            if readable:  # the server answered: stop sending, as a client would
                break
            piece = CHUNK[: total - sent]
            try:
                sock.sendall(f"{len(piece):x}\r\n".encode() + piece + b"\r\n" if chunked else piece)
            except (BrokenPipeError, ConnectionResetError):
                break
            sent += len(piece)
            assert time.monotonic() - started < timeout_s, "the server never answered"
        else:
            if chunked:
                sock.sendall(b"0\r\n\r\n")
        raw = b""
        while b"\r\n\r\n" not in raw:
            data = sock.recv(65536)
            assert data, f"the connection closed without an answer after {sent} bytes"
            raw += data
        elapsed = time.monotonic() - started
        header_block, _, body = raw.partition(b"\r\n\r\n")
        lines = header_block.decode("latin-1").split("\r\n")
        response_headers = {k.lower(): v.strip() for k, v in (line.split(":", 1) for line in lines[1:])}
        length = int(response_headers.get("content-length", "0"))
        while len(body) < length:
            data = sock.recv(65536)
            if not data:
                break
            body += data
        return int(lines[0].split()[1]), response_headers, body, sent, elapsed
    finally:
        sock.close()


@pytest.fixture
def server(tmp_path: Path):  # type: ignore[no-untyped-def]
    with live_server_on(tmp_path) as live:
        with live.app.state.session_factory() as db:
            make_user(db)
        yield live


def test_anonymous_300_mb_json_is_refused_at_once_without_memory_growth(server) -> None:  # type: ignore[no-untyped-def]
    before = rss_bytes()
    status, _, body, sent, elapsed = send_streamed(
        server.port, "/api/blocks/1/predictions", total=300 * MiB,
        headers={"Content-Type": "application/json", "Accept": "application/json"})
    grown = rss_bytes() - before
    assert status == 401 and json.loads(body) == {"detail": "Log in first."}
    assert sent < 32 * MiB, f"the server let {sent} bytes in before answering"
    assert elapsed < 5, f"refused after {elapsed:.1f} s"
    assert grown < 30 * MiB, f"server memory grew by {grown / MiB:.0f} MiB"


def test_logged_in_oversized_bodies_get_413_declared_or_streamed(server) -> None:  # type: ignore[no-untyped-def]
    cookie, csrf = http_login(server.url, "alice")
    headers = {"Cookie": cookie, "X-CSRF-Token": csrf, "Content-Type": "application/json",
               "Accept": "application/json"}
    # Declared too large: answered from the headers alone.
    status, _, body, sent, _ = send_streamed(server.port, "/api/blocks/1/predictions", total=300 * MiB,
                                             headers=headers)
    assert status == 413 and "at most 1 MiB" in json.loads(body)["detail"]
    assert sent < 32 * MiB
    # Chunked, no Content-Length: counted as it streams and cut at the limit.
    before = rss_bytes()
    status, _, body, sent, elapsed = send_streamed(server.port, "/api/blocks/1/predictions", total=300 * MiB,
                                                   headers=headers, chunked=True)
    assert status == 413 and "at most 1 MiB" in json.loads(body)["detail"], body
    assert sent < 32 * MiB and elapsed < 10
    assert rss_bytes() - before < 30 * MiB


def test_the_public_tablet_api_has_the_limit_too(server) -> None:  # type: ignore[no-untyped-def]
    status, _, body, _, _ = send_streamed(server.port, "/api/tablet/responses/1/submit", total=5 * MiB,
                                          headers={"Content-Type": "application/json"}, chunked=True)
    assert status == 413, body
    # Under the limit the route answers as usual (this tablet is unknown: 401 from the route itself).
    response = httpx.put(f"{server.url}/api/tablet/responses/1/answers/q1", json={"value": 1})
    assert response.status_code == 401 and "tablet" in response.json()["detail"]


def test_anonymous_100_mb_multipart_upload_is_refused_before_it_is_parsed(server) -> None:  # type: ignore[no-untyped-def]
    status, _, _, sent, elapsed = send_streamed(
        server.port, "/studies/upload", total=100 * MiB,
        headers={"Content-Type": "multipart/form-data; boundary=xyz", "Accept": "text/html"}, chunked=True)
    assert status == 401 and sent < 32 * MiB and elapsed < 5


def test_the_design_upload_has_its_own_larger_limit(server) -> None:  # type: ignore[no-untyped-def]
    cookie, csrf = http_login(server.url, "alice")
    headers = {"Cookie": cookie}

    def upload(size: int) -> httpx.Response:
        return httpx.post(f"{server.url}/studies/upload", headers=headers, data={"csrf_token": csrf},
                          files={"design": ("big.yaml", b"#" * size, "application/x-yaml")})

    # Over the general 1 MiB, under the upload's 2 MiB: the route's own, clearer refusal.
    assert "larger than 256 KiB" in upload(int(1.5 * MiB)).text
    too_big = upload(3 * MiB)
    assert too_big.status_code == 413 and "at most 2 MiB" in too_big.json()["detail"]


def test_anonymous_pages_still_redirect_to_login_and_login_still_works(server) -> None:  # type: ignore[no-untyped-def]
    page = httpx.get(f"{server.url}/studies", headers={"Accept": "text/html"})
    assert page.status_code == 303 and page.headers["location"].startswith("/login")
    http_login(server.url, "alice")  # POST /login is public: raises if it did not log in
    tablet = httpx.get(f"{server.url}/t")
    assert tablet.status_code == 200


def test_html_refusals_are_pages_that_name_the_limit(server) -> None:  # type: ignore[no-untyped-def]
    cookie, csrf = http_login(server.url, "alice")
    status, headers, body, _, _ = send_streamed(
        server.port, "/studies", total=5 * MiB,
        headers={"Cookie": cookie, "Accept": "text/html", "Content-Type": "application/x-www-form-urlencoded"})
    assert status == 413 and headers["content-type"].startswith("text/html")
    assert "at most 1 MiB" in body.decode()


def test_describe_bytes() -> None:
    assert describe_bytes(MiB) == "1 MiB"
    assert describe_bytes(256 * 1024) == "256 KiB"
    assert describe_bytes(1500) == "1,500 bytes"
