"""What both real-robot adapters' tests assert of a velocity stream, from the arrival times."""

from __future__ import annotations

import statistics
from collections.abc import Sequence

import pytest


def assert_streamed_at(times: Sequence[float], rate_hz: float, duration_s: float) -> None:
    """One message per tick of the fixed rate for the motion's duration.

    A stalled event loop (a loaded 2-core machine, a VM pause) skips the ticks it slept through and
    never sends them in a burst: a gap of k periods stands for k - 1 skipped ticks, so the count
    must match the ticks that were not skipped, and may never exceed the ticks there were.
    """
    period = 1.0 / rate_hz
    expected = round(rate_hz * duration_s)
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    skipped = sum(max(0, round(gap / period) - 1) for gap in gaps)
    assert len(times) <= expected, f"{len(times)} messages for {expected} ticks: a burst"
    assert len(times) + skipped >= expected - 2, (
        f"{len(times)} messages and {skipped} skipped ticks of {expected}"
    )
    assert statistics.median(gaps) == pytest.approx(period, rel=0.15)
    assert max(gaps) < 0.3  # velocity controllers time out after about 0.5 s without a message
