// The one reconnecting WebSocket every page uses (wizard console, remote, tablet, camera, live view,
// the console's questionnaire page). A dropped link is opened again after a backoff that starts at
// 0.5 s and doubles up to 8 s, and goes back to 0.5 s once a connection opens; a close code in
// `stopCodes` (by default 4403 "not allowed" and 4404 "no such thing") ends it for good.
//
//   const link = openSocket("/ws/remote", {
//     protocols: consoleProtocols(),  // console sockets only: the login's CSRF token (see below)
//     onConnecting(socket) {},        // a new WebSocket was made (before it opens)
//     onOpen(socket) {},
//     onMessage(event, socket) {},
//     onClose(event, retrying) {},    // retrying: whether it will be opened again
//   });
//   link.send(text) -> false when not connected; link.socket: the current WebSocket (or null);
//   link.reconnect(): open now if not open or opening; link.close(): stop for good.

export const FIRST_RETRY_MS = 500;
export const SOCKET_PROTOCOL = "study-app";

// What a console page offers as WebSocket subprotocols: the app's protocol and the session's CSRF
// token as "csrf.<token>". The token travels in the Sec-WebSocket-Protocol header rather than the
// URL, so it never lands in access logs or the browser history; the server answers "study-app".
export function consoleProtocols() {
  const token = document.querySelector('meta[name="csrf-token"]').content;
  return [SOCKET_PROTOCOL, `csrf.${token}`];
}
export const LAST_RETRY_MS = 8000;

// `path` is a path on this server ("/ws/remote?x=1") or a function returning one (called at each
// connection).
export function openSocket(path, hooks = {}) {
  const { onConnecting, onOpen, onMessage, onClose, binaryType, protocols, stopCodes = [4403, 4404] } = hooks;
  const link = { socket: null, retryMs: FIRST_RETRY_MS, stopped: false, timer: null };

  function connect() {
    link.timer = null;
    if (link.stopped) return;
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const target = typeof path === "function" ? path() : path;
    const url = `${scheme}://${location.host}${target}`;
    const socket = protocols ? new WebSocket(url, protocols) : new WebSocket(url);
    if (binaryType) socket.binaryType = binaryType;
    link.socket = socket;
    if (onConnecting) onConnecting(socket);
    socket.addEventListener("open", () => {
      link.retryMs = FIRST_RETRY_MS;
      if (onOpen) onOpen(socket);
    });
    socket.addEventListener("message", (event) => { if (onMessage) onMessage(event, socket); });
    socket.addEventListener("close", (event) => {
      if (link.socket === socket) link.socket = null;
      const retrying = !link.stopped && !stopCodes.includes(event.code);
      if (onClose) onClose(event, retrying);
      if (!retrying) return;
      clearTimeout(link.timer);
      link.timer = setTimeout(connect, link.retryMs);  // the server restarted: connect again
      link.retryMs = Math.min(link.retryMs * 2, LAST_RETRY_MS);
    });
  }

  link.send = (data) => {
    if (!link.socket || link.socket.readyState !== WebSocket.OPEN) return false;
    link.socket.send(data);
    return true;
  };
  link.isOpen = () => !!link.socket && link.socket.readyState === WebSocket.OPEN;
  link.reconnect = () => {
    if (link.stopped || (link.socket && link.socket.readyState <= WebSocket.OPEN)) return;
    clearTimeout(link.timer);
    connect();
  };
  link.close = () => {
    link.stopped = true;
    clearTimeout(link.timer);
    if (link.socket) link.socket.close();
  };

  connect();
  return link;
}
