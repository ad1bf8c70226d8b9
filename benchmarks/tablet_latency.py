"""Tablet latencies: console push -> tablet nudge, and one saved answer, against a real server process.

The server runs in its own process (`study-app serve`, SQLite). A tablet (an HTTP client holding the
device cookie plus a WebSocket on /t/ws) is paired to a participant through the console routes.
Measured:

- push: the console's POST "questionnaire for block 1" (re-pushing an open one still nudges) until
  the tablet's WebSocket receives the refresh nudge, then until its GET /api/tablet/state returns
  the questionnaire (what the participant waits for);
- answer: one PUT /api/tablet/responses/{id}/answers/{item} (validated and committed) round trip.

    .venv/bin/python benchmarks/tablet_latency.py [--pushes 200] [--answers 1000]

Prints one JSON line: {"push_to_state_p50_ms", "push_to_state_p99_ms", "answer_p50_ms", ...}.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import statistics
import tempfile
import time
from pathlib import Path

import httpx
from _server import prepare_paper_study, served  # benchmarks/_server.py: the script folder is on sys.path
from websockets.asyncio.client import connect

PASSWORD = "benchmark password 1"
KIRBY_KEYS = [
    "soc_positive",
    "soc_humanlike",
    "soc_social",
    "nat_hopeful",
    "nat_natural",
    "sec_calm",
    "sec_safe",
    "com_control",
    "com_relaxed",
    "com_near",
]


def csrf_of(html: str) -> str:
    match = re.search(r'name="csrf-token" content="([^"]+)"', html)
    if match is None:
        raise RuntimeError("no CSRF token on the page")
    return match.group(1)


def pct(values: list[float], q: float) -> float:
    return round(statistics.quantiles(values, n=100, method="inclusive")[int(q) - 1], 3)


async def run(base: str, pushes: int, answers: int) -> dict[str, float | int | str]:
    console = httpx.AsyncClient(base_url=base)
    tablet = httpx.AsyncClient(base_url=base)
    csrf = csrf_of((await console.get("/login")).text)
    await console.post("/login", data={"username": "exp", "password": PASSWORD, "csrf_token": csrf})
    csrf = csrf_of((await console.get("/studies")).text)
    page = (await tablet.get("/t")).text
    code = "".join(re.search(r'id="pair-code">(\d{3}) (\d{3})<', page).groups())  # type: ignore[union-attr]
    participant = "/studies/paper/participants/P01"
    await console.post(f"{participant}/tablet", data={"pairing_code": code, "csrf_token": csrf})
    cookie = "; ".join(f"{k}={v}" for k, v in tablet.cookies.items())
    ws = await connect(base.replace("http://", "ws://") + "/t/ws", additional_headers={"Cookie": cookie})
    assert json.loads(await ws.recv())["type"] == "hello"
    nudge_ms: list[float] = []
    state_ms: list[float] = []
    for i in range(pushes + 10):
        sent = time.perf_counter_ns()
        await console.post(f"{participant}/questionnaires", data={"moment": "block-1", "csrf_token": csrf,
                                                                 "override_reason": "benchmark: no block run"})
        while json.loads(await asyncio.wait_for(ws.recv(), 10)).get("reason") != "questionnaire":
            pass
        nudged = time.perf_counter_ns()
        state = (await tablet.get("/api/tablet/state")).json()
        done = time.perf_counter_ns()
        assert state["state"] == "questionnaire"
        if i >= 10:  # warm-up
            nudge_ms.append((nudged - sent) / 1e6)
            state_ms.append((done - sent) / 1e6)
    rid = state["response_id"]
    answer_ms: list[float] = []
    for i in range(answers + 20):
        key = KIRBY_KEYS[i % len(KIRBY_KEYS)]
        body = {"value": 1 + i % 7, "rev": 1 + i // len(KIRBY_KEYS)}
        sent = time.perf_counter_ns()
        response = await tablet.put(f"/api/tablet/responses/{rid}/answers/{key}", json=body)
        took = (time.perf_counter_ns() - sent) / 1e6
        assert response.status_code == 200, response.text
        if i >= 20:
            answer_ms.append(took)
    await ws.close()
    await console.aclose()
    await tablet.aclose()
    return {
        "benchmark": "tablet_latency",
        "database": "sqlite",
        "pushes": pushes,
        "answers": answers,
        "push_to_nudge_p50_ms": pct(nudge_ms, 50),
        "push_to_nudge_p99_ms": pct(nudge_ms, 99),
        "push_to_state_p50_ms": pct(state_ms, 50),
        "push_to_state_p99_ms": pct(state_ms, 99),
        "answer_p50_ms": pct(answer_ms, 50),
        "answer_p99_ms": pct(answer_ms, 99),
        "answer_max_ms": round(max(answer_ms), 3),
        "load_average_1m": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count() or 0,
        "measured": "console POST -> tablet WebSocket nudge -> tablet state fetched; one answer PUT round trip",
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pushes", type=int, default=200)
    parser.add_argument("--answers", type=int, default=1000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="tablet-latency-") as tmp:
        data_dir = Path(tmp) / "data"
        prepare_paper_study(data_dir, {"exp": "experimenter"}, PASSWORD)
        with served(data_dir, Path(tmp) / "server.log") as (base, _pid):
            result = asyncio.run(run(base, args.pushes, args.answers))
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
