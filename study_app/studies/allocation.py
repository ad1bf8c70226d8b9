"""Counterbalanced allocation: Williams designs dealt in seeded permuted blocks.

Everything here is a pure function: the studies service stores the table and its hash when the
study starts and calls these to build and check it.

Reproducibility is the point of this module. A study's allocation must come out identical from its
seed on any machine, Python or NumPy version, years later, so that an auditor can recompute it. That
rules out ``random`` and NumPy's generator streams (their algorithms are not a stable contract across
versions) and Python's ``hash()`` (salted per process). Every shuffle here instead sorts items by the
SHA-256 digest of a canonical string naming the item's place in the study; SHA-256 and UTF-8 are
fixed by standards, so the result only changes if this file's algorithm changes (the golden test
guards that, and ``ALGORITHM`` is part of the table hash).
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import TypedDict

# Recorded in every table hash: bump it whenever the dealing or the shuffle changes, so that a stored
# hash can never silently match a table built by a different algorithm.
ALGORITHM = "williams-permuted-blocks-sha256/v1"


class AllocationRow(TypedDict):
    """One slot of the allocation table as JSON: 1-based slot and condition names in period order."""

    slot: int
    order: list[str]


def williams_design(n_conditions: int) -> list[tuple[int, ...]]:
    """Return the sequences of a Williams design for ``n_conditions`` conditions (numbered from 0).

    For even n this is one balanced Latin square (n sequences); for odd n the square plus its mirror
    image (2n sequences), because a single square cannot balance carry-over when n is odd. In the
    result every condition appears equally often in every position, and every ordered pair of distinct
    conditions appears equally often as neighbours (first-order carry-over balance). For two
    conditions this is AB/BA.
    """
    _require_int(n_conditions, "n_conditions")
    if n_conditions < 1:
        raise ValueError(f"n_conditions must be at least 1, got {n_conditions}")
    if n_conditions == 1:
        return [(0,)]
    # First row 0, 1, n-1, 2, n-2, ...: its successive differences are all distinct mod n, which is
    # what makes the cyclic shifts below carry-over balanced (Williams 1949).
    first_row = [0] + [(j + 1) // 2 if j % 2 == 1 else n_conditions - j // 2 for j in range(1, n_conditions)]
    square = [tuple((c + shift) % n_conditions for c in first_row) for shift in range(n_conditions)]
    if n_conditions % 2 == 0:
        return square
    return square + [tuple(reversed(row)) for row in square]


def block_size(n_conditions: int) -> int:
    """Return how many slots one permuted block holds: the number of Williams sequences."""
    return len(williams_design(n_conditions))


def build_allocation_table(conditions: Sequence[str], n_slots: int, seed: int) -> list[tuple[str, ...]]:
    """Return the condition order for each of ``n_slots`` slots (index 0 is slot 1).

    Slots are dealt in permuted blocks: each block holds every Williams sequence once, in an order
    drawn from ``(seed, block index)``. After every complete block the design is exactly balanced;
    in between, no sequence is more than one ahead of another.
    """
    names = _validated_conditions(conditions)
    _require_int(n_slots, "n_slots")
    if n_slots < 1:
        raise ValueError(
            f"n_slots must be at least 1 (the number of participants to allocate), got {n_slots}"
        )
    _require_int(seed, "seed")
    design = williams_design(len(names))
    table: list[tuple[str, ...]] = []
    block = 0
    while len(table) < n_slots:
        for index in _seeded_permutation(len(design), f"allocation:{seed}:{block}"):
            table.append(tuple(names[c] for c in design[index]))
        block += 1
    return table[:n_slots]


def allocation_as_json(conditions: Sequence[str], n_slots: int, seed: int) -> list[AllocationRow]:
    """Return the allocation table as ``[{"slot": 1, "order": [...]}, ...]`` in slot order."""
    table = build_allocation_table(conditions, n_slots, seed)
    return [{"slot": slot, "order": list(order)} for slot, order in enumerate(table, start=1)]


def table_hash(
    table: Sequence[Sequence[str]],
    *,
    conditions: Sequence[str] | None = None,
    seed: int | None = None,
) -> str:
    """Return the SHA-256 hex digest of the canonical JSON of an allocation table.

    The canonical document holds the algorithm version, the conditions, the seed and the table, so
    a recorded hash pins down how the table was made and not only what it says. Pass the study's
    ``conditions`` and ``seed`` when recording and checking; both default to null in the document.
    """
    rows = [_validated_row(row, slot) for slot, row in enumerate(table, start=1)]
    names = None if conditions is None else list(_validated_conditions(conditions))
    if names is not None:
        expected = sorted(names)
        for slot, row in enumerate(rows, start=1):
            if sorted(row) != expected:
                raise ValueError(f"slot {slot} order {row} is not a permutation of the conditions {names}")
    if seed is not None:
        _require_int(seed, "seed")
    document = {"algorithm": ALGORITHM, "conditions": names, "seed": seed, "table": rows}
    return hashlib.sha256(_canonical_json(document)).hexdigest()


class AllocatedParticipant(TypedDict):
    """One registered participant in the allocation document: code, slot and condition order."""

    code: str
    slot: int
    order: list[str]


def participant_allocation(
    *, seed: int, conditions: Sequence[str], participants: Iterable[AllocatedParticipant]
) -> dict[str, object]:
    """Return the canonical document of who was allocated what: seed, conditions and, per participant
    code (sorted), the slot and condition order.

    Unlike :func:`table_hash`'s table (the slots drawn in advance), this records the allocation that
    happened, so its hash (:func:`allocation_hash`) changes with every registration and pins down the
    allocation behind a report: the slot also fixes the task orders (:func:`task_order`).
    """
    _require_int(seed, "seed")
    names = list(_validated_conditions(conditions))
    rows: list[AllocatedParticipant] = []
    for person in participants:
        _require_int(person["slot"], "slot")
        rows.append({"code": str(person["code"]), "slot": person["slot"],
                     "order": _validated_row(person["order"], person["slot"])})
    rows.sort(key=lambda row: row["code"])
    return {"algorithm": ALGORITHM, "seed": seed, "conditions": names, "participants": rows}


def allocation_hash(document: Mapping[str, object]) -> str:
    """Return the SHA-256 hex digest of an allocation document's canonical JSON (sorted keys, no
    spaces, UTF-8), as anyone can recompute it from the document in the exports."""
    return hashlib.sha256(_canonical_json(dict(document))).hexdigest()


def task_order(tasks: Sequence[str], *, seed: int, slot: int, period: int) -> list[str]:
    """Return the randomized order of ``tasks`` for the participant in ``slot`` during ``period``.

    Slots and periods count from 1. The order is drawn from ``(seed, slot, period)`` alone, so it can
    be recomputed at any time; repeated task names are allowed (a task done twice in a block).
    """
    _require_int(seed, "seed")
    for value, name in ((slot, "slot"), (period, "period")):
        _require_int(value, name)
        if value < 1:
            raise ValueError(f"{name} counts from 1, got {value}")
    task_list = list(tasks)
    for position, task in enumerate(task_list, start=1):
        if not isinstance(task, str) or not task.strip():
            raise ValueError(f"task {position} must be a non-empty string, got {task!r}")
    order = _seeded_permutation(len(task_list), f"tasks:{seed}:{slot}:{period}")
    return [task_list[index] for index in order]


def balance(orders: Iterable[Sequence[str]]) -> dict[tuple[str, ...], int]:
    """Count how many participants received each condition order."""
    return dict(Counter(tuple(order) for order in orders))


def next_free_slot(n_slots: int, occupied_slots: Iterable[int]) -> int | None:
    """Return the lowest slot (1-based) not held by an active participant, or None if all are taken.

    An excluded participant's slot is simply left out of ``occupied_slots``, so the next registration
    refills it and the design stays balanced.
    """
    _require_int(n_slots, "n_slots")
    occupied = set()
    for slot in occupied_slots:
        _require_int(slot, "occupied slot")
        if not 1 <= slot <= n_slots:
            raise ValueError(f"occupied slot {slot} is outside the table's slots 1..{n_slots}")
        occupied.add(slot)
    return next((slot for slot in range(1, n_slots + 1) if slot not in occupied), None)


def _seeded_permutation(n_items: int, namespace: str) -> list[int]:
    """Return ``range(n_items)`` sorted by SHA-256 of ``"{namespace}:{index}"``: a version-proof shuffle."""

    def digest(index: int) -> bytes:
        return hashlib.sha256(f"{namespace}:{index}".encode()).digest()

    # The index breaks (astronomically unlikely) digest ties, keeping the order total.
    return sorted(range(n_items), key=lambda index: (digest(index), index))


def _canonical_json(document: object) -> bytes:
    return json.dumps(document, sort_keys=True, separators=(",", ":"), ensure_ascii=False).encode("utf-8")


def _validated_conditions(conditions: Sequence[str]) -> tuple[str, ...]:
    if isinstance(conditions, str):
        raise ValueError(f"conditions must be a sequence of names, not the single string {conditions!r}")
    names = tuple(conditions)
    if not names:
        raise ValueError("conditions must name at least one condition")
    for position, name in enumerate(names, start=1):
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"condition {position} must be a non-empty string, got {name!r}")
    duplicates = sorted(name for name, count in Counter(names).items() if count > 1)
    if duplicates:
        raise ValueError(f"condition names must be unique; repeated: {', '.join(duplicates)}")
    return names


def _validated_row(row: Sequence[str], slot: int) -> list[str]:
    if isinstance(row, str):
        raise ValueError(f"slot {slot} must be a sequence of condition names, not the string {row!r}")
    names = list(row)
    if not names or not all(isinstance(name, str) and name for name in names):
        raise ValueError(f"slot {slot} must list non-empty condition names, got {names!r}")
    return names


def _require_int(value: object, name: str) -> None:
    # bool is an int subclass; True as a seed or count is a bug, not a value.
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
