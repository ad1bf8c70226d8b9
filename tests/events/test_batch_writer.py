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
    writer = BatchWriter(factory)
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
            result = await writer.run(append(i), refusals=(Refused,))
            with factory() as db:  # the reply comes after the commit: another session sees the event
                committed_before_reply.append(
                    db.scalar(select(func.count()).select_from(Event).where(Event.type == f"t.{i}")) == 1)
            return result

        return await asyncio.gather(
            *(one(i) for i in range(40)), writer.run(refused, refusals=(Refused,)), writer.run(broken, refusals=(Refused,)), return_exceptions=True)

    results = asyncio.run(main())
    assert results[:40] == list(range(40))
    assert isinstance(results[40], Refused) and isinstance(results[41], RuntimeError)
    assert all(committed_before_reply)
    types = _events(factory, study_id)
    assert sorted(types[1:]) == sorted(f"t.{i}" for i in range(40)) and "t.broken" not in types


def test_urgent_work_goes_between_the_units_of_a_running_batch(factory: sessionmaker[Session]) -> None:
    """A wizard's command (urgent) waits for at most one unit of answer work: the batch being run
    commits what it has done, the command runs, then the rest of the batch. Nothing is lost."""
    import threading
    import time

    with factory() as db:
        study_id = studies.create_study(db, design=studies.load_preset("paper"), actor="t").id
    writer = BatchWriter(factory)
    first_unit_running = threading.Event()

    def slow(i: int):  # type: ignore[no-untyped-def]
        def work(db: Session) -> int:
            first_unit_running.set()
            time.sleep(0.02)  # 40 units: a batch of 0.8 s
            append_event(db, study_id=study_id, type=f"answer.{i}", actor="t")
            return i
        return work

    def command(db: Session) -> str:
        append_event(db, study_id=study_id, type="command", actor="wizard")
        return "done"

    async def main() -> tuple[list[int], str, float]:
        batch = [asyncio.ensure_future(writer.run(slow(i))) for i in range(40)]
        await asyncio.to_thread(first_unit_running.wait)
        started = time.perf_counter()
        reply = await writer.run(command, urgent=True)
        took = time.perf_counter() - started
        return list(await asyncio.gather(*batch)), reply, took

    answers, reply, took = asyncio.run(main())
    assert answers == list(range(40)) and reply == "done"
    assert took < 0.4, f"the command waited {took:.2f} s: for the whole batch (0.8 s), not one unit"
    types = _events(factory, study_id)[1:]  # after the study's own creation event
    position = types.index("command")
    assert 0 < position < 39, f"the command ran at position {position} of the batch, not inside it"
    assert sorted(types[:position] + types[position + 1:], key=lambda t: int(t.split(".")[1])) == \
        [f"answer.{i}" for i in range(40)]
