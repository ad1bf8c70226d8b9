"""Writes the small designs of the R reference (run once; the CSVs are committed beside it).

Run from the repository root: ``.venv/bin/python tests/analysis/r_reference/make_designs.py``.
Every design is a long CSV with the columns the CLI reads: subject, group (between factor, blank
where unknown), condition, scale, item, value (blank = unanswered). Ratings are 1-7 integers drawn
from a fixed seed, with a condition effect and, in some designs, a group x condition interaction.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent


def _ratings(rng: np.random.Generator, subject_level: float, shift: float, k_items: int) -> list[int]:
    noise = rng.normal(0, 1.0, k_items)
    return [int(v) for v in np.clip(np.rint(4 + subject_level + shift + noise), 1, 7)]


def _design(rng, groups: dict[str, int], conditions: list[str], scales: dict[str, int],
            effects: dict[str, float], interaction: dict[tuple[str, str], float]) -> list[dict]:
    rows = []
    number = 0
    for group, size in groups.items():
        for _ in range(size):
            number += 1
            subject = f"S{number:02d}"
            level = rng.normal(0, 0.8)
            for condition in conditions:
                shift = effects.get(condition, 0.0) + interaction.get((group, condition), 0.0)
                for scale, k_items in scales.items():
                    for index, value in enumerate(_ratings(rng, level, shift, k_items), start=1):
                        rows.append({"subject": subject, "group": group, "condition": condition,
                                     "scale": scale, "item": f"{scale}{index}", "value": value})
    return rows


def _write(name: str, rows: list[dict]) -> None:
    with (HERE / f"{name}.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=["subject", "group", "condition", "scale", "item", "value"])
        writer.writeheader()
        writer.writerows(rows)


def main() -> None:
    rng = np.random.default_rng(19)
    # Two conditions, AB/BA balanced, a 3-item scale and a one-item scale.
    _write("balanced_2", _design(rng, {"AB": 6, "BA": 6}, ["gestures", "remote"], {"comfort": 3, "overall": 1},
                                 {"gestures": 0.8}, {("BA", "remote"): 0.4}))
    # The case: 9 vs 16 after listwise deletion, three conditions, a 4-item scale.
    _write("unbalanced_3", _design(rng, {"G1": 9, "G2": 16}, ["a", "b", "c"], {"trust": 4, "ease": 2},
                                   {"b": 0.3, "c": 0.6}, {("G1", "c"): -0.7}))
    # Three groups of unequal size, four conditions.
    _write("unbalanced_4", _design(rng, {"ABCD": 4, "BCDA": 6, "CDAB": 7}, ["a", "b", "c", "d"], {"like": 3},
                                   {"a": 0.5, "d": -0.4}, {("BCDA", "b"): 0.8}))
    # Six subjects, four conditions, no between factor (Mauchly with three contrasts).
    _write("rm_4_n6", _design(rng, {"": 6}, ["w", "x", "y", "z"], {"score": 3}, {"x": 0.6, "z": 1.0}, {}))
    # Missing answers: blank items, a score lost (fewer than half answered), a blank group.
    rows = _design(rng, {"AB": 7, "BA": 7}, ["a", "b", "c"], {"trust": 4}, {"c": 0.7}, {})
    blanks = [("S02", "a", "trust1"), ("S05", "b", "trust3"), ("S09", "c", "trust2"),
              ("S11", "a", "trust1"), ("S11", "a", "trust2"), ("S11", "a", "trust3")]
    for row in rows:
        if (row["subject"], row["condition"], row["item"]) in blanks:
            row["value"] = ""
        if row["subject"] == "S13":
            row["group"] = ""
    _write("missing_3", rows)
    # Degenerate: two subjects and three conditions (the crash of issue 19).
    _write("two_subjects_3", [
        {"subject": s, "group": "", "condition": c, "scale": "s", "item": "s1", "value": v}
        for s, values in (("S1", (3, 5, 4)), ("S2", (2, 6, 6))) for c, v in zip("abc", values, strict=True)
    ])
    # Degenerate: every subject's difference between the two conditions is the same (+2).
    _write("constant_difference_2", [
        {"subject": s, "group": "", "condition": c, "scale": "s", "item": "s1", "value": v}
        for s, base in (("S1", 3), ("S2", 2), ("S3", 1), ("S4", 4)) for c, v in (("a", base), ("b", base + 2))
    ])


if __name__ == "__main__":
    main()
