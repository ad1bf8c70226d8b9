"""The app's one database writer: commits many small writes together (group commit), and runs the
event bus's writes (a wizard's command, a Stop) ahead of everything else.

Why one writer: 100 tablets saving answers as they are given made 100 concurrent one-row
transactions. On SQLite they queued for its single writer lock by polling (a waiting writer sleeps
up to 100 ms between tries, so the tail reached seconds and then "database is locked" after
busy_timeout), and every commit paid its own fsync. On PostgreSQL they took a pooled connection each
and waited for the pool. And when the event bus wrote on a connection of its own, a wizard's
command waited behind the tablets' batches for SQLite's lock. Here the writes of all requests
waiting at the same moment run one after another on one session, and are committed by ONE commit,
after which every request in the batch is answered: an answer is still acknowledged only once it
is committed, and each commit carries as many answers as have arrived meanwhile.

A unit of work is `work(db) -> result`: it reads and changes rows but does not commit. A refusal
(one of the exception types the caller names in `refusals`, which a unit raises only before it
writes anything: e.g. an invalid answer) goes to that unit's caller and the batch carries on. If a
unit raises anything else, the batch is rolled back and each of its units is run again alone with
its own commit, so one bad request never takes the others down with it and its error reaches its
caller. Work that must commit by itself (it has its own retry logic) is run with `alone=True`.

`urgent=True` work (the event bus's) runs alone and before any waiting batch, in the order it was
submitted (which keeps the event log's sequence numbers in publish order); a batch being run stops
between two of its units when urgent work is waiting: it commits what it has done, and its other
units wait for the next batch. So a command waits for at most a slice of answer work.

It is a thread, not the event loop, so that the loop never waits for the database: on SQLite a
write must wait while any other connection (a request thread, the CLI, another process) holds the
write lock, and the loop then serves no socket, no heartbeat and no Stop. Nothing else in the
process writes through this thread's session at the same time, so it never waits behind its own
batches for SQLite's lock.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from sqlalchemy.orm import Session, sessionmaker

log = logging.getLogger(__name__)

T = TypeVar("T")
MAX_BATCH = 64  # bounds the latency a batch adds to its first request
IDLE_EXIT_S = 30.0


@dataclass(eq=False)
class _Job:
    work: Callable[[Session], Any]
    future: asyncio.Future[Any]
    loop: asyncio.AbstractEventLoop
    alone: bool
    refusals: tuple[type[Exception], ...]


class BatchWriter:
    def __init__(self, session_factory: sessionmaker[Session], *, name: str = "db-writer") -> None:
        self._session_factory = session_factory
        self._name = name
        # The thread ends after IDLE_EXIT_S without work (an app that is gone leaves no
        # thread behind) and is started again by the next unit; the condition's lock makes "nothing
        # waiting, so end" and "enqueue, then make sure a thread runs" exclude each other.
        self._wake = threading.Condition()
        self._urgent: deque[_Job] = deque()
        self._waiting: deque[_Job] = deque()
        self._thread: threading.Thread | None = None

    async def run(self, work: Callable[[Session], T], *, alone: bool = False, urgent: bool = False,
                  refusals: tuple[type[Exception], ...] = ()) -> T:
        """Run `work(db)` on the writer thread; returns once its transaction is committed."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[T] = loop.create_future()
        job = _Job(work, future, loop, alone or urgent, refusals)
        with self._wake:
            (self._urgent if urgent else self._waiting).append(job)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
                self._thread.start()
            self._wake.notify()
        return await future

    def _next(self) -> list[_Job] | None:
        """The next urgent unit by itself, else a batch of waiting units; None: time to end."""
        with self._wake:
            while not (self._urgent or self._waiting):
                if not self._wake.wait(IDLE_EXIT_S) and not (self._urgent or self._waiting):
                    self._thread = None
                    return None
            if self._urgent:
                return [self._urgent.popleft()]
            return self._take_batch()

    def _run(self) -> None:
        while (batch := self._next()) is not None:
            self._run_batch(batch)

    def _take_batch(self) -> list[_Job]:
        batch = [self._waiting.popleft()]
        while self._waiting and len(batch) < MAX_BATCH:
            batch.append(self._waiting.popleft())
        return batch

    def _run_batch(self, batch: list[_Job]) -> None:
        """The batch's units that can share a commit, together; then those that must be alone. Units
        left over when urgent work arrives go back to the head of the queue."""
        together = [job for job in batch if not job.alone]
        done = self._run_together(together) if together else 0
        unfinished = together[done:]
        if unfinished:  # urgent work came first: the rest of the batch waits, in its order
            later = [job for job in batch if job.alone or job in unfinished]
            with self._wake:
                self._waiting.extendleft(reversed(later))
            return
        for job in batch:
            if job.alone:
                self._alone(job)

    def _run_together(self, jobs: list[_Job]) -> int:
        """Runs jobs[:n] in one transaction and settles them; returns n (the rest are not touched)."""
        if len(jobs) == 1:
            self._alone(jobs[0])
            return 1
        outcomes: list[tuple[Any, BaseException | None]] = []
        try:
            with self._session_factory() as db:
                for job in jobs:
                    if outcomes and self._urgent:
                        break  # commit what is done; the command goes next
                    try:
                        outcomes.append((job.work(db), None))
                    except job.refusals as refusal:
                        outcomes.append((None, refusal))
                db.commit()
        except Exception:
            # Someone's work failed (or the commit did): nothing of this batch is stored. Each unit
            # again by itself, so the failure is that request's alone.
            for job in jobs:
                self._alone(job)
            return len(jobs)
        for job, (result, error) in zip(jobs, outcomes, strict=False):
            _settle(job, result, error)
        return len(outcomes)

    def _alone(self, job: _Job) -> None:
        """One unit in its own transaction; settles its future."""
        try:
            result = self._commit_alone(job.work)
        except BaseException as exc:  # handed to the awaiting request, which answers for it
            _settle(job, None, exc)
            return
        _settle(job, result, None)

    def _commit_alone(self, work: Callable[[Session], T]) -> T:
        with self._session_factory() as db:
            result = work(db)
            db.commit()
            return result


def _settle(job: _Job, result: Any, error: BaseException | None) -> None:
    def settle() -> None:
        if job.future.done():  # the request was cancelled (its client went away)
            return
        if error is not None:
            job.future.set_exception(error)
        else:
            job.future.set_result(result)

    try:
        job.loop.call_soon_threadsafe(settle)
    except RuntimeError:  # the loop is closed: the server is stopping, nobody is waiting
        log.debug("batch writer: result for a closed event loop dropped")

