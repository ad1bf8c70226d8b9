"""The event timeline export (JSONL + CSV per block, through the CLI) and restart safety: a new app
on the same database carries on the block where the old one stopped."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text
from sqlalchemy.orm import Session
from support import login, socket_protocols

from study_app.config import Settings
from study_app.events.log import verify_chain

from .test_socket import _participant, is_event, is_type, receive


@pytest.fixture
def settings(migrated_url: str, tmp_path: Path) -> Settings:
    return Settings(data_dir=tmp_path / "data", database_url=migrated_url, secret_key="test-secret-key",
                    enable_viser=False, robot_time_scale=50.0)


def run_two_trials(ws: Any) -> None:
    receive(ws, is_type("hello"))
    ws.send_text(json.dumps({"type": "block", "action": "start"}))
    receive(ws, is_type("snapshot"))
    for name in ("turn_left", "look_up"):
        ws.send_text(json.dumps({"type": "trial", "action": "start"}))
        receive(ws, is_event("trial.started"))
        ws.send_text(json.dumps({"type": "command", "name": name}))
        receive(ws, is_event("command.result", name=name))
        ws.send_text(json.dumps({"type": "trial", "action": "complete"}))
        receive(ws, is_event("trial.completed"))


def test_restart_mid_block_loses_nothing(settings: Settings, db: Session) -> None:
    from study_app.main import create_app

    slug, code, blocks = _participant(db)
    with TestClient(create_app(settings)) as first:
        token = login(first, "alice")
        with first.websocket_connect(f"/ws/blocks/{blocks[0]}", subprotocols=socket_protocols(token)) as ws:
            run_two_trials(ws)
            ws.send_text(json.dumps({"type": "trial", "action": "start"}))
            receive(ws, is_event("trial.started", position=3))
    # A new process: everything comes back from the database, and the robot where it was.
    with TestClient(create_app(settings)) as second:
        assert second.app.state.wizard.robot.state().heading_rad == pytest.approx(0.785398, abs=1e-3)
        token = login(second, "alice")
        snapshot = second.get(f"/api/blocks/{blocks[0]}/state").json()
        assert snapshot["block"]["status"] == "running"
        assert [t["status"] for t in snapshot["trials"]][:3] == ["completed", "completed", "running"]
        assert snapshot["current_position"] == 3 and snapshot["trials"][2]["started_at"]
        with second.websocket_connect(f"/ws/blocks/{blocks[0]}", subprotocols=socket_protocols(token)) as ws:
            hello = receive(ws, is_type("hello"))
            assert hello["snapshot"]["current_position"] == 3
            ws.send_text(json.dumps({"type": "trial", "action": "complete"}))
            assert receive(ws, is_event("trial.completed", position=3))["event"]["payload"]["duration_s"] > 0
        page = second.get(f"/studies/{slug}/participants/{code}/blocks/1")
        assert page.status_code == 200 and "wz-config" in page.text
    study_id = db.execute(text("select id from study")).scalar_one()
    assert verify_chain(db, study_id=study_id) is None


def test_export_events_writes_block_timelines(settings: Settings, db: Session, client: TestClient,
                                              tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from study_app import cli
    from study_app.cli.exports import cmd_export_events

    slug, code, blocks = _participant(db)
    token = login(client, "alice")
    with client.websocket_connect(f"/ws/blocks/{blocks[0]}", subprotocols=socket_protocols(token)) as ws:
        run_two_trials(ws)
    out = tmp_path / "exports"
    args = cli.build_parser().parse_args(["export-events", slug, "--participant", code, "--out", str(out)])
    assert args.func is cmd_export_events
    assert cmd_export_events(args, settings) == 0
    files = sorted(p.name for p in out.iterdir())
    assert len(files) == 5 and all(name.startswith(f"{slug}_{code}_") for name in files)
    assert sum(name.startswith(f"{slug}_{code}_part") for name in files) == 4
    first_csv = next(out.glob("*_part1_*.csv"))
    rows = list(csv.DictReader(first_csv.open()))
    assert [r["type"] for r in rows][:2] == ["block.started", "trial.started"]
    results = [r for r in rows if r["type"] == "command.result"]
    assert [r["command"] for r in results] == ["turn_left", "look_up"]
    for row in results:
        assert row["status"] == "completed" and row["source"] == "wizard" and row["trial_position"]
        stamps = [int(row[f"{s}_mono_ns"]) for s in ("issued", "dispatched", "acknowledged", "completed")]
        assert stamps == sorted(stamps)
        assert float(row["completed_ms"]) >= float(row["dispatched_ms"]) >= 0
        assert float(row["t_s"]) > 0
    lines = next(out.glob("*_part1_*.jsonl")).read_text().splitlines()
    assert len(lines) == len(rows)
    assert json.loads(lines[0])["participant"] == code
    assert next(out.glob("*_part2_*.csv")).read_text().count("\n") == 1  # the other block: header only
    # One row per trial of both blocks: the two completed ones with their outcome and duration.
    trials = list(csv.DictReader((out / f"{slug}_{code}_trials.csv").open()))
    assert len(trials) == 12 and [t["period"] for t in trials] == ["1"] * 6 + ["2"] * 6
    assert [(t["status"], t["outcome"]) for t in trials[:3]] == [("completed", "success")] * 2 + [("pending", "")]
    assert float(trials[0]["duration_s"]) > 0 and trials[2]["duration_s"] == ""

    with pytest.raises(cli.CliError, match="P99"):
        cmd_export_events(cli.build_parser().parse_args(
            ["export-events", slug, "--participant", "P99", "--out", str(out)]), settings)
