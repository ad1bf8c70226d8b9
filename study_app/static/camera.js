// The camera page: getUserMedia, then JPEG frames over /ws/camera while the console has the browser
// camera on for this participant's block. Each binary message: 8 bytes float64 (capture time, ms) + JPEG.
import { openSocket } from "/static/socket.js";

const config = JSON.parse(document.getElementById("camera-config").textContent);
const status = document.getElementById("camera-status");
const say = (text) => { status.textContent = text; };

if (!config.paired) {
  setInterval(async () => {
    const r = await fetch("/camera/status", { headers: { Accept: "application/json" } });
    if (r.ok && (await r.json()).paired) location.reload();
  }, 2000);
} else {
  start();
}

async function start() {
  const video = document.getElementById("camera-video");
  const canvas = document.getElementById("camera-canvas");
  let stream;
  try {
    stream = await navigator.mediaDevices.getUserMedia({ video: { width: 640, height: 480, facingMode: "user" }, audio: false });
  } catch (err) {
    say(`No camera: ${err.message}`);
    return;
  }
  video.srcObject = stream;
  await video.play();
  let active = false, fps = config.fps, busy = false, sent = 0;
  // A camera unpaired meanwhile (4403) keeps trying, as the page cannot do anything else.
  const link = openSocket("/ws/camera", {
    binaryType: "arraybuffer",
    stopCodes: [],
    onMessage(e) {
      const msg = JSON.parse(e.data);
      if (msg.type === "status") { active = msg.active; fps = msg.fps || fps; say(active ? "Sending to the console" : "Paired: waiting for the console to start the camera"); }
      if (msg.type === "error") say(msg.message);
    },
    onClose() { active = false; say("Reconnecting…"); },
  });
  const tick = () => {
    setTimeout(tick, 1000 / fps);
    const socket = link.socket;
    if (!active || busy || !link.isOpen() || socket.bufferedAmount > 500000) return;
    busy = true;  // latest frame wins: a frame still encoding or in flight means this tick is skipped
    canvas.width = video.videoWidth; canvas.height = video.videoHeight;
    canvas.getContext("2d").drawImage(video, 0, 0);
    const captured = performance.timeOrigin + performance.now();
    canvas.toBlob(async (blob) => {
      busy = false;
      if (!blob) return;
      const head = new DataView(new ArrayBuffer(8));
      head.setFloat64(0, captured);
      if (link.send(await new Blob([head.buffer, blob]).arrayBuffer())) sent += 1;
    }, "image/jpeg", 0.7);
  };
  tick();
}
