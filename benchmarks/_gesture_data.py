"""The imported gesture dataset the gesture benchmarks read (``make model`` writes it)."""

from __future__ import annotations

import sys
from pathlib import Path

from gesture_model.datasets import GestureDataset


def imported_dataset(path: Path) -> GestureDataset:
    """The dataset at ``path``, or exit with status 2 saying how to make it."""
    try:
        return GestureDataset.load(path)
    except ValueError as error:
        print(f"{error}\n(run `make model` or `gesture-model import-iri SRC {path}` first)", file=sys.stderr)
        raise SystemExit(2) from None
