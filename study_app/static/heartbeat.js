// The dead-man heartbeat of a page that can move the robot (wizard console, remote page and its
// gamepad; protocol in docs/wizard.md). The page sends {"type":"heartbeat"} at the interval the
// server's hello gives; the server stops a motion whose controller it has not heard from for the
// window, and echoes each heartbeat, so this side also notices a link that went silent.
const HEARTBEAT = '{"type":"heartbeat"}';
const SILENT_AFTER = 10;  // intervals without a word from the server: the link is down

export class Heartbeat {
  // onSilence(true) when the server has gone silent, onSilence(false) when it is heard again.
  constructor(onSilence) {
    this.onSilence = onSilence;
    this.socket = null;
    this.intervalMs = 0;
    this.lastHeard = 0;
    this.silent = false;
    this.worker = new Worker("/static/heartbeat-worker.js");
    this.worker.onmessage = () => this.tick();
  }

  // A socket said hello: beat on it every `intervalMs`.
  attach(socket, intervalMs) {
    this.socket = socket;
    this.intervalMs = intervalMs;
    this.heard();
    this.worker.postMessage(intervalMs);
  }

  detach() {
    this.socket = null;
    this.worker.postMessage(0);
  }

  // Any message from the server.
  heard() {
    this.lastHeard = performance.now();
    if (this.silent) { this.silent = false; this.onSilence(false); }
  }

  // True for the server's echo, which the page has nothing else to do with.
  isEcho(raw) { return raw === HEARTBEAT; }

  tick() {
    if (!this.socket || this.socket.readyState !== WebSocket.OPEN) return;
    this.socket.send(HEARTBEAT);
    if (!this.silent && performance.now() - this.lastHeard > SILENT_AFTER * this.intervalMs) {
      this.silent = true;
      this.onSilence(true);
    }
  }
}
