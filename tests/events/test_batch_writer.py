"""The batching writer on a real database: many units per commit, a refusal or a failure stays the
caller's own, and a caller hears back only after its unit is committed."""

from __future__ import annotations

import asyncio

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from study_app.events.batch_writer import BatchWriter
from study_app.events.log import append_event
from study_app.events.models import Event
from study_app.studies import service as studies


class Refused(ValueError):
    pass


def _events(factory: sessionmaker[Session], study_id: int) -> list[str]:
    with factory() as db:
        return list(db.scalars(select(Event.type).where(Event.study_id == study_id).order_by(Event.seq)))


@pytest.fixture
def factory(settings) -> sessionmaker[Session]:  # type: ignore[no-untyped-def]
    from study_app.db import make_engine, make_session_factory

    engine = make_engine(settings.resolved_database_url())
    yield make_session_factory(engine)
    engine.dispose()


def test_units_share_commits_and_keep_their_own_errors(factory: sessionmaker[Session]) -> None:
    with factory() as db:
        study_id = studies.create_study(db, design=studies.load_preset("paper"), actor="t").id
    writer = BatchWriter(factory, refusals=(Refused,))
    committed_before_reply: list[bool] = []

    def append(i: int):  # type: ignore[no-untyped-def]
        def work(db: Session) -> int:
            append_event(db, study_id=study_id, type=f"t.{i}", actor="t")
            return i
        return work

    def refused(db: Session) -> None:
        raise Refused("no")

    def broken(db: Session) -> None:
        append_event(db, study_id=study_id, type="t.broken", actor="t")
        raise RuntimeError("boom")  # after a write: its batch is rolled back and rerun unit by unit

    async def main() -> list[object]:
        async def one(i: int) -> object:
            result = await writer.run(append(i))
            with factory() as db:  # the reply comes after the commit: another session sees the event
                committed_before_reply.append(
                    db.scalar(select(func.count()).select_from(Event).where(Event.type == f"t.{i}")) == 1)
            return result

        return await asyncio.gather(
            *(one(i) for i in range(40)), writer.run(refused), writer.run(broken), return_exceptions=True)

    results = asyncio.run(main())
    assert results[:40] == list(range(40))
    assert isinstance(results[40], Refused) and isinstance(results[41], RuntimeError)
    assert all(committed_before_reply)
    types = _events(factory, study_id)
    assert sorted(types[1:]) == sorted(f"t.{i}" for i in range(40)) and "t.broken" not in types
