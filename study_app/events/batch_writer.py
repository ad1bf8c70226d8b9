"""One database thread that commits many small writes together (group commit).

Why: 100 tablets saving answers as they are given made 100 concurrent one-row transactions. On
SQLite they queued for its single writer lock by polling (a waiting writer sleeps up to 100 ms
between tries, so the tail reached seconds and then "database is locked" after busy_timeout), and
every commit paid its own fsync (~4 ms here: at most ~250 commits/s). On PostgreSQL they took a
pooled connection each and waited for the pool. Here the writes of all requests waiting at the
same moment run one after another on one thread and one session, and are committed by ONE commit,
after which every request in the batch is answered: an answer is still acknowledged only once it
is committed, and each commit carries as many answers as have arrived meanwhile.

A unit of work is `work(db) -> result`: it reads and changes rows but does not commit. A refusal
(one of the `refusals` exception types, which a unit raises only before it writes anything: e.g. an
invalid answer) goes to that unit's caller and the batch carries on. If a unit raises anything
else, the batch is rolled back and each of its units is run again alone with its own commit, so
one bad request never takes the others down with it and its error reaches its caller.
Work that must commit by itself (it has its own retry logic) is run with `alone=True`: it gets a
fresh session to itself, still on the one thread, so it never contends with the batches.
"""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from sqlalchemy.orm import Session, sessionmaker

log = logging.getLogger(__name__)

T = TypeVar("T")
MAX_BATCH = 64  # bounds the latency a batch adds to its first request
IDLE_EXIT_S = 30.0


@dataclass
class _Job:
    work: Callable[[Session], Any]
    future: asyncio.Future[Any]
    loop: asyncio.AbstractEventLoop
    alone: bool


class BatchWriter:
    def __init__(self, session_factory: sessionmaker[Session], *, name: str = "batch-writer",
                 refusals: tuple[type[Exception], ...] = ()) -> None:
        self._session_factory = session_factory
        self._refusals = refusals
        self._name = name
        self._queue: queue.SimpleQueue[_Job] = queue.SimpleQueue()
        # The thread ends after IDLE_EXIT_S without work (an app that is gone leaves no thread
        # behind) and is started again by the next unit; the lock makes "queue empty, so end"
        # and "enqueue, then make sure a thread runs" exclude each other.
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    async def run(self, work: Callable[[Session], T], *, alone: bool = False) -> T:
        """Run `work(db)` on the writer thread; returns once its transaction is committed."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[T] = loop.create_future()
        with self._lock:
            self._queue.put(_Job(work, future, loop, alone))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
                self._thread.start()
        return await future

    def _run(self) -> None:
        while True:
            try:
                first = self._queue.get(timeout=IDLE_EXIT_S)
            except queue.Empty:
                with self._lock:
                    if self._queue.empty():
                        self._thread = None
                        return
                continue
            batch = [first]
            while len(batch) < MAX_BATCH:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            together = [job for job in batch if not job.alone]
            if together:
                self._run_together(together)
            for job in batch:
                if job.alone:
                    self._run_alone(job)

    def _run_together(self, jobs: list[_Job]) -> None:
        if len(jobs) == 1:
            self._run_alone(jobs[0])
            return
        outcomes: list[tuple[Any, BaseException | None]] = []
        try:
            with self._session_factory() as db:
                for job in jobs:
                    try:
                        outcomes.append((job.work(db), None))
                    except self._refusals as refusal:
                        outcomes.append((None, refusal))
                db.commit()
        except Exception:
            # Someone's work failed (or the commit did): nothing of this batch is stored. Each unit
            # again by itself, so the failure is that request's alone.
            for job in jobs:
                self._run_alone(job)
            return
        for job, (result, error) in zip(jobs, outcomes, strict=True):
            _resolve(job, result, error)

    def _run_alone(self, job: _Job) -> None:
        try:
            with self._session_factory() as db:
                result = job.work(db)
                db.commit()
        except BaseException as exc:  # handed to the awaiting request, which answers for it
            _resolve(job, None, exc)
            return
        _resolve(job, result, None)


def _resolve(job: _Job, result: Any, error: BaseException | None) -> None:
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
