"""Many writers of one study at the same moment, through a real server (uvicorn, as in production):
registrations, tablet submissions and wizard commands all succeed, their events get consecutive
sequence numbers, and `study-app verify-log` finds the hash chain intact. On SQLite and PostgreSQL.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import httpx
from sqlalchemy import select
from support import PASSWORD, LiveServer, http_login, make_user, socket_protocols
from websockets.sync.client import connect

from study_app.config import Settings
from study_app.db import make_engine, make_session_factory
from study_app.events.models import Event
from study_app.studies import service as studies
from study_app.studies.models import Participant

REGISTRATIONS = 16
TABLETS = 8
COMMANDS = 12


def _answers_for(instrument: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """A valid answer for every item of the tablet's view of an instrument."""
    answers = {}
    for item in instrument["items"]:
        if item.get("choices"):
            value: Any = item["choices"][0]["value"]
        elif item.get("points") or item.get("min") is not None:
            value = item.get("min", 1)
        else:
            value = "fine"
        answers[item["key"]] = {"value": value, "rev": 1}
    return answers


def _tablet_with_open_questionnaire(base: str, console: httpx.Client, csrf: str, code: str) -> tuple[httpx.Client, int, dict]:
    tablet = httpx.Client(base_url=base)
    pairing = re.search(r'id="pair-code">(\d{3}) (\d{3})<', tablet.get("/t").text)
    assert pairing, "the tablet page shows a pairing code"
    participant = f"/studies/paper/participants/{code}"
    paired = console.post(f"{participant}/tablet", data={"pairing_code": "".join(pairing.groups()), "csrf_token": csrf})
    assert paired.status_code == 303, paired.text
    pushed = console.post(f"{participant}/questionnaires", data={"moment": "block-1", "csrf_token": csrf,
                                                                 "override_reason": "test: no block run"})
    assert pushed.status_code == 303, pushed.text
    state = tablet.get("/api/tablet/state").json()
    assert state["state"] == "questionnaire", state
    return tablet, state["response_id"], _answers_for(state["instrument"])


def test_concurrent_writers_of_one_study_get_consecutive_events(database_url: str, tmp_path: Path) -> None:
    from study_app.migrate import upgrade

    upgrade(database_url)
    engine = make_engine(database_url)
    with make_session_factory(engine)() as db:
        make_user(db, "alice", role="admin")  # sees every study, whatever its members
        study = studies.create_study(db, design=studies.load_preset("paper"), actor="t")
        wizard_block = studies.register_participant(db, study=study, actor="t", code="W01").blocks[0].id
        for i in range(TABLETS):
            studies.register_participant(db, study=study, actor="t", code=f"T{i:02d}")
        study_id = study.id
    settings = Settings(data_dir=tmp_path / "data", database_url=database_url, secret_key="live-secret",
                        enable_viser=False, robot_time_scale=50.0)
    with LiveServer(settings) as live:
        cookie, csrf = http_login(live.url, "alice", PASSWORD)
        console = httpx.Client(base_url=live.url, headers={"Cookie": cookie}, timeout=30)
        tablets = [_tablet_with_open_questionnaire(live.url, console, csrf, f"T{i:02d}") for i in range(TABLETS)]
        ws = connect(f"{live.url.replace('http', 'ws')}/ws/blocks/{wizard_block}",
                     additional_headers={"Cookie": cookie}, subprotocols=socket_protocols(csrf))
        assert json.loads(ws.recv(timeout=10))["type"] == "hello"
        ws.send(json.dumps({"type": "block", "action": "start"}))

        # Every writer waits at the barrier, then all fire at once.
        writers = REGISTRATIONS + TABLETS + 1
        start = threading.Barrier(writers)
        outcomes: list[str] = []

        def register(i: int) -> None:
            with httpx.Client(base_url=live.url, headers={"Cookie": cookie}, timeout=30) as client:
                start.wait()
                reply = client.post("/studies/paper/participants", data={"code": f"R{i:02d}", "csrf_token": csrf})
            outcomes.append(f"register R{i:02d}: {reply.status_code}")

        def submit(tablet: httpx.Client, response_id: int, answers: dict) -> None:
            start.wait()
            reply = tablet.post(f"/api/tablet/responses/{response_id}/submit",
                                json={"submission_id": f"submission-{response_id:08d}", "answers": answers})
            outcomes.append(f"submit {response_id}: {reply.status_code}")

        def command() -> None:
            start.wait()
            for i in range(COMMANDS):
                ws.send(json.dumps({"type": "command", "name": ["turn_left", "turn_right"][i % 2], "id": f"c{i}"}))
            issued = set()
            while len(issued) < COMMANDS:
                message = json.loads(ws.recv(timeout=30))
                assert message.get("type") != "error", message
                event = message.get("event") or {}
                if event.get("type") == "command.issued":
                    issued.add(event["payload"]["command_id"])
            outcomes.append(f"commands: {len(issued)}")

        threads = [threading.Thread(target=register, args=(i,)) for i in range(REGISTRATIONS)]
        threads += [threading.Thread(target=submit, args=t) for t in tablets]
        threads.append(threading.Thread(target=command))
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=60)
        ws.close()
        console.close()
        for tablet, _, _ in tablets:
            tablet.close()

    expected = ({f"register R{i:02d}: 303" for i in range(REGISTRATIONS)}
                | {f"submit {rid}: 200" for _, rid, _ in tablets} | {f"commands: {COMMANDS}"})
    assert set(outcomes) == expected, sorted(set(outcomes) - expected)
    with make_session_factory(engine)() as db:
        events = db.execute(select(Event.seq, Event.type).where(Event.study_id == study_id)
                            .order_by(Event.seq)).all()
        participants = db.scalars(select(Participant).where(Participant.study_id == study_id)).all()
    engine.dispose()
    assert [e.seq for e in events] == list(range(1, len(events) + 1))
    types = [e.type for e in events]
    assert types.count("participant.registered") == 1 + TABLETS + REGISTRATIONS
    assert types.count("questionnaire.submitted") == TABLETS
    assert types.count("command.issued") == COMMANDS
    # The registrations were allocated one after another: no two participants share a slot.
    assert len({p.slot for p in participants}) == len(participants) == 1 + TABLETS + REGISTRATIONS

    cli = subprocess.run(
        [sys.executable, "-m", "study_app.cli", "verify-log", "paper"],
        env={**os.environ, "STUDY_APP_DATABASE_URL": database_url, "STUDY_APP_DATA_DIR": str(tmp_path / "data")},
        capture_output=True, text=True, timeout=120,
    )
    assert cli.returncode == 0, cli.stdout + cli.stderr
    assert f"OK: {len(events)} events" in cli.stdout and "hash chain intact" in cli.stdout
