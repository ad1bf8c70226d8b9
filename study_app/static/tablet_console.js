// The console's questionnaire page stays current: the server nudges it over a WebSocket when the
// participant's tablet answers, submits, connects or goes away, and the page reloads its tablet
// status and responses table over HTTP (the login is checked there). The forms are left alone, so
// a half-typed pairing code survives.
import { consoleProtocols, openSocket } from "/static/socket.js";

const REPLACED = ["tablet-state", "responses"];
let pending = null;

async function refresh() {
  let response;
  try {
    response = await fetch(location.pathname, { headers: { accept: "text/html" }, cache: "no-store" });
  } catch {
    return; // the next nudge or reconnection tries again
  }
  if (!response.ok) return;
  const fresh = new DOMParser().parseFromString(await response.text(), "text/html");
  for (const id of REPLACED) {
    const next = fresh.getElementById(id);
    const shown = document.getElementById(id);
    if (next && shown) shown.replaceWith(document.importNode(next, true));
  }
}

// Logged out (4403): nothing to watch. Any other close: reconnect with the shared backoff.
openSocket(`${location.pathname}/ws`, {
  protocols: consoleProtocols(),
  stopCodes: [4403],
  onMessage() {
    // A burst of taps on the tablet becomes one reload.
    clearTimeout(pending);
    pending = setTimeout(refresh, 200);
  },
});
