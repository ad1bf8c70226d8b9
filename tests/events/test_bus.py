"""The event bus persists first, then broadcasts: a subscriber always finds the event committed,
in publish order."""

from __future__ import annotations

import asyncio
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from study_app.db import make_engine, make_session_factory
from study_app.events.batch_writer import BatchWriter
from study_app.events.bus import EventBus
from study_app.events.models import Event
from study_app.studies import service as studies


def test_subscribers_see_committed_events_in_order(db: Session, settings: Any) -> None:
    study = studies.create_study(db, design=studies.load_preset("paper"), actor="alice")
    engine = make_engine(settings.resolved_database_url())
    factory = make_session_factory(engine)
    seen: list[tuple[int, bool]] = []

    def check_committed(message: dict[str, Any]) -> None:
        with factory() as other:  # another connection: sees only committed rows
            stored = other.scalar(select(Event).where(Event.study_id == study.id, Event.seq == message["seq"]))
            seen.append((message["seq"], stored is not None and stored.type == message["type"]))

    async def main() -> None:
        bus = EventBus(BatchWriter(factory))
        bus.subscribe(check_committed)
        await asyncio.gather(*(bus.publish(study_id=study.id, type=f"test.{i}", actor="t", payload={"i": i})
                               for i in range(20)))

    asyncio.run(main())
    engine.dispose()
    assert all(ok for _, ok in seen) and len(seen) == 20
    assert [seq for seq, _ in seen] == sorted(seq for seq, _ in seen)
    types = db.scalars(select(Event.type).where(Event.study_id == study.id, Event.type.like("test.%"))
                       .order_by(Event.seq)).all()
    assert types == [f"test.{i}" for i in range(20)]
