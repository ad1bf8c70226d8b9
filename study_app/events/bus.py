"""The in-process event bus: every event is persisted first (append_event, committed), then broadcast.

Database work runs in submission order, so the event log's sequence numbers follow the order
things were published: either on one dedicated thread (the loop never waits for the database;
right for PostgreSQL over a network), or `inline` on the loop itself (SQLite in WAL mode commits in
well under a millisecond, and skipping the thread hand-off avoids waiting for the GIL, which costs
up to its 5 ms switch interval on a busy machine). A unit of work is a function `work(db) -> list[Event]` that changes rows and appends
the events describing the change in the same transaction, so a row never changes without its event.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

from sqlalchemy.orm import Session, sessionmaker

from study_app.events.log import append_event
from study_app.events.models import Event

log = logging.getLogger(__name__)

T = TypeVar("T")
Subscriber = Callable[[dict[str, Any]], None]


def event_message(event: Event) -> dict[str, Any]:
    """The JSON form of an event that consoles receive and the export writes."""
    return {
        "seq": event.seq,
        "type": event.type,
        "actor": event.actor,
        "wall_time": event.wall_time.isoformat(timespec="microseconds") + "Z",
        "mono_ns": event.mono_ns,
        "participant_id": event.participant_id,
        "block_id": event.block_id,
        "trial_id": event.trial_id,
        "payload": event.payload,
    }


class EventBus:
    def __init__(self, session_factory: sessionmaker[Session], *, inline: bool = False) -> None:
        self._session_factory = session_factory
        self.inline = inline
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="event-bus-db")
        self._subscribers: list[Subscriber] = []
        self._db: Session | None = None

    def subscribe(self, callback: Subscriber) -> Callable[[], None]:
        """`callback(event_message)` after each event is committed (on the loop; must not block)."""
        self._subscribers.append(callback)
        return lambda: self._subscribers.remove(callback) if callback in self._subscribers else None

    async def run(self, work: Callable[[Session], T]) -> T:
        """Run `work(db)` on the database thread in its own committed transaction (no broadcast)."""
        def job() -> T:
            with self._unit_of_work() as db:
                return work(db)

        return await self._call(job)

    @contextlib.contextmanager
    def _unit_of_work(self) -> Iterator[Session]:
        """One committed transaction on the bus's one long-lived session (only ever used by one
        thread at a time: the loop when inline, else the single database thread). Emptied after
        every unit, so nothing read in one unit is served stale in the next."""
        if self._db is None:
            self._db = self._session_factory()
        db = self._db
        try:
            yield db
            db.commit()
        except BaseException:
            db.rollback()
            raise
        finally:
            db.expunge_all()

    async def _call(self, job: Callable[[], T]) -> T:
        if self.inline:
            return job()
        return await asyncio.get_running_loop().run_in_executor(self._executor, job)

    async def transact(self, work: Callable[[Session], list[Event]]) -> list[dict[str, Any]]:
        """Commit `work`'s changes and events, then broadcast the events; returns them as messages."""
        def job() -> list[dict[str, Any]]:
            with self._unit_of_work() as db:
                events = work(db)
                db.flush()
                return [event_message(e) for e in events]

        messages = await self._call(job)
        for message in messages:
            self._deliver(message)
        return messages

    async def publish(self, **fields: Any) -> dict[str, Any]:
        """Persist one event (append_event's keyword arguments), then broadcast it."""
        messages = await self.transact(lambda db: [append_event(db, **fields)])
        return messages[0]

    def _deliver(self, message: dict[str, Any]) -> None:
        for callback in list(self._subscribers):
            try:
                callback(message)
            except Exception:
                log.exception("event bus: subscriber %r failed", callback)

    def close(self) -> None:
        def release() -> None:
            if self._db is not None:
                self._db.close()
                self._db = None

        if self.inline:
            release()
        else:
            self._executor.submit(release)
        self._executor.shutdown(wait=True)
