"""Robot tests are async; they run through anyio's pytest plugin (`@pytest.mark.anyio`), each on
the plain asyncio loop and on uvloop, the loop uvicorn runs in production (its clock is cached to
the millisecond, which once made the streams send every tick two or three times)."""

from __future__ import annotations

import pytest


@pytest.fixture(
    params=[
        pytest.param(("asyncio", {}), id="asyncio"),
        pytest.param(("asyncio", {"use_uvloop": True}), id="uvloop"),
    ]
)
def anyio_backend(request: pytest.FixtureRequest) -> tuple[str, dict[str, bool]]:
    return request.param
