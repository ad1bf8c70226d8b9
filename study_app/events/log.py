"""The append-only, hash-chained event log of a study.

Each row stores the hash of the row before it (per study), so editing or deleting any row breaks
the chain from that row on; `verify_chain` finds the first broken link.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import Connection, bindparam, column, false, func, insert, select, table, update
from sqlalchemy.orm import Session

from study_app.clock import monotonic_ns, utcnow
from study_app.events.models import Event

GENESIS_HASH = "0" * 64


def event_hash(
    *,
    prev_hash: str,
    study_id: int,
    seq: int,
    wall_time: datetime,
    mono_ns: int,
    actor: str,
    type: str,
    participant_id: int | None,
    block_id: int | None,
    trial_id: int | None,
    payload: dict[str, Any],
) -> str:
    document = {
        "prev": prev_hash,
        "study": study_id,
        "seq": seq,
        # Microsecond ISO text: both databases store at least that precision.
        "wall": wall_time.replace(tzinfo=None).isoformat(timespec="microseconds"),
        "mono": mono_ns,
        "actor": actor,
        "type": type,
        "participant": participant_id,
        "block": block_id,
        "trial": trial_id,
        "payload": payload,
    }
    canonical = json.dumps(document, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


# Built once: the wizard path appends an event per command, and building these statements costs
# more than running them (SQLAlchemy then finds their compiled form in its cache).
# The study table by name (lightweight): the event log sits under the studies domain.
_STUDY = table("study", column("id"))
# PostgreSQL: FOR NO KEY UPDATE, not FOR UPDATE: it still excludes a second appender, but does not
# wait for (or deadlock with) the FOR KEY SHARE lock that inserting any row referencing the study
# takes, e.g. a registration's participant row inserted before its event in the same transaction.
_LOCK_STUDY = (select(_STUDY.c.id).where(_STUDY.c.id == bindparam("study_id"))
               .with_for_update(key_share=True))
# SQLite: a write statement makes the connection the database's one writer (waiting for the lock up
# to busy_timeout) and starts its transaction. It matches no row, so it writes nothing: no page of
# the study row (which holds the whole design) is copied into the WAL for every event.
_TAKE_SQLITE_WRITE_LOCK = update(_STUDY).where(false()).values(id=_STUDY.c.id)
_LAST_EVENT = (select(Event.seq, Event.hash).where(Event.study_id == bindparam("study_id"))
               .order_by(Event.seq.desc()).limit(1))
_INSERT_EVENT = insert(Event)  # run on the Connection: a plain Core insert


def lock_study_for_append(db: Session, *, study_id: int) -> None:
    """Make the caller's transaction the only one that may append to (or allocate in) the study
    until it commits or rolls back; other writers wait for it.

    Why this is needed on SQLite: Python's sqlite3 starts a transaction only at the first INSERT or
    UPDATE, so a SELECT before that runs outside any transaction and without the write lock; two
    writers could both read the same "last event" and then both insert its successor. SQLite ignores
    FOR UPDATE, so the lock is taken with a write statement instead. On PostgreSQL the study row
    is locked; after the lock, each later statement sees everything committed before it.
    """
    _lock(db.connection(), study_id)


def _lock(connection: Connection, study_id: int) -> None:
    if connection.dialect.name == "sqlite":
        connection.execute(_TAKE_SQLITE_WRITE_LOCK)
    else:
        connection.execute(_LOCK_STUDY, {"study_id": study_id})


def append_event(
    db: Session,
    *,
    study_id: int,
    type: str,
    actor: str,
    payload: dict[str, Any] | None = None,
    participant_id: int | None = None,
    block_id: int | None = None,
    trial_id: int | None = None,
    wall_time: datetime | None = None,
    mono: int | None = None,
) -> Event:
    """Add the next event of the study to the caller's transaction; returns it (not attached to
    the session: the row is inserted directly, an event is never changed after it is written).

    Two writers sharing one database cannot hand out the same sequence number: the caller's
    transaction takes the study's write lock (`lock_study_for_append`) before the last event is
    read, so the read cannot be stale. The unique (study_id, seq) constraint backs this up.
    """
    connection = db.connection()
    _lock(connection, study_id)
    last = connection.execute(_LAST_EVENT, {"study_id": study_id}).first()
    seq = (last.seq + 1) if last else 1
    prev_hash = last.hash if last else GENESIS_HASH
    wall = (wall_time or utcnow()).replace(tzinfo=None)
    body = {
        "study_id": study_id,
        "seq": seq,
        "wall_time": wall,
        "mono_ns": mono if mono is not None else monotonic_ns(),
        "actor": actor,
        "type": type,
        "participant_id": participant_id,
        "block_id": block_id,
        "trial_id": trial_id,
        "payload": json.loads(json.dumps(payload or {})),  # only JSON survives the round trip
    }
    row = {**body, "prev_hash": prev_hash, "hash": event_hash(prev_hash=prev_hash, **body)}
    (event_id,) = connection.execute(_INSERT_EVENT, row).inserted_primary_key or (None,)
    return Event(id=event_id, **row)


@dataclass(frozen=True)
class ChainBreak:
    seq: int
    reason: str


def verify_chain(db: Session, *, study_id: int) -> ChainBreak | None:
    """Recompute the chain in sequence order; return the first broken link, or None if intact."""
    expected_prev = GENESIS_HASH
    expected_seq = 1
    rows = db.scalars(select(Event).where(Event.study_id == study_id).order_by(Event.seq)).yield_per(1000)
    for event in rows:
        if event.seq != expected_seq:
            return ChainBreak(expected_seq, f"event {expected_seq} is missing (next stored is {event.seq})")
        if event.prev_hash != expected_prev:
            return ChainBreak(event.seq, "its stored previous hash does not match the event before it")
        recomputed = event_hash(
            prev_hash=event.prev_hash,
            study_id=event.study_id,
            seq=event.seq,
            wall_time=event.wall_time,
            mono_ns=event.mono_ns,
            actor=event.actor,
            type=event.type,
            participant_id=event.participant_id,
            block_id=event.block_id,
            trial_id=event.trial_id,
            payload=event.payload,
        )
        if recomputed != event.hash:
            return ChainBreak(event.seq, "its content was changed after it was written")
        expected_prev = event.hash
        expected_seq += 1
    return None


def count_events(db: Session, *, study_id: int) -> int:
    return db.scalar(select(func.count()).select_from(Event).where(Event.study_id == study_id)) or 0
