// The heartbeat's clock. A worker's timers keep their rate in a hidden tab, where the page's own
// are slowed to once a second (the server would take that for a frozen link and stop the robot).
let timer = null;
self.onmessage = (e) => {
  clearInterval(timer);
  timer = e.data > 0 ? setInterval(() => self.postMessage("tick"), e.data) : null;
};
