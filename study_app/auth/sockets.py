"""The open console WebSockets of each account, so that disabling an account (or resetting its
password) closes them at once instead of leaving a wizard console connected until it reloads."""

from __future__ import annotations

import contextlib
import threading
import weakref
from typing import Any

from starlette.websockets import WebSocket, WebSocketState

# Close code of a socket whose login ended: the pages stop reconnecting on it (socket.js stopCodes).
LOGIN_ENDED = 4403


def _is_open(websocket: WebSocket) -> bool:
    return (websocket.application_state == WebSocketState.CONNECTED
            and websocket.client_state == WebSocketState.CONNECTED)


class ConsoleSockets:
    """Weak sets: a socket that ended and was collected leaves by itself, nothing to unregister."""

    def __init__(self) -> None:
        self._by_user: dict[int, weakref.WeakSet[WebSocket]] = {}
        self._lock = threading.Lock()

    def add(self, experimenter_id: int, websocket: WebSocket) -> None:
        with self._lock:
            self._by_user.setdefault(experimenter_id, weakref.WeakSet()).add(websocket)

    def open_count(self, experimenter_id: int) -> int:
        with self._lock:
            sockets = list(self._by_user.get(experimenter_id, ()))
        return sum(1 for ws in sockets if _is_open(ws))

    async def close_user(self, experimenter_id: int, reason: str) -> int:
        """Closes every open console socket of the account (the endpoints' receive loops then end
        as for any close: a wizard console's motions are stopped); how many were open."""
        with self._lock:
            sockets = list(self._by_user.pop(experimenter_id, ()))
        closed = 0
        for websocket in sockets:
            if not _is_open(websocket):
                continue
            with contextlib.suppress(Exception):  # it closed meanwhile
                await websocket.close(code=LOGIN_ENDED, reason=reason)
                closed += 1
        return closed


def console_sockets_of(app: Any) -> ConsoleSockets:
    """The app's registry (create_app makes one per app)."""
    sockets: ConsoleSockets = app.state.console_sockets
    return sockets
