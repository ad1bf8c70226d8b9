"""The event bus's tuned SQLite connection: NORMAL sync, no automatic checkpoints on it, and its
own checkpoints keeping the WAL from growing."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from sqlalchemy import text

from study_app.events.sqlite_log import SqliteEventLog
from study_app.migrate import upgrade


def test_tuned_connection_and_checkpoints(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'log.sqlite3'}"
    upgrade(url)
    event_log = SqliteEventLog(url, checkpoint_interval_s=0.05)
    with event_log.sessions() as db:
        assert db.execute(text("PRAGMA synchronous")).scalar() == 1  # NORMAL
        assert db.execute(text("PRAGMA wal_autocheckpoint")).scalar() == 0
        assert db.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        for i in range(300):
            db.execute(text("INSERT INTO audit (at, actor, action, details) VALUES (CURRENT_TIMESTAMP, 't', :a, '{}')"),
                       {"a": f"a{i}"})
            db.commit()
    assert (tmp_path / "log.sqlite3-wal").stat().st_size > 0  # 300 commits, none copied back yet
    event_log.start()
    deadline = time.monotonic() + 5
    while event_log.checkpoints < 2 and time.monotonic() < deadline:  # the thread's own rounds
        time.sleep(0.02)
    assert event_log.checkpoints >= 2
    event_log.close()  # stops the thread and checkpoints one last time
    with pytest.raises(ValueError, match="sqlite"):
        SqliteEventLog("postgresql+psycopg://x/y")
