// The report page: the report's frame as tall as the report (the page scrolls, not the frame), and
// a reload when the number of submitted questionnaires changes ("live as data comes in").
const frame = document.getElementById("report-frame");
if (frame) {
  // The frame keeps this page's origin (its sandbox allows that, not scripts): its height is readable.
  const fit = () => {
    const doc = frame.contentDocument;
    // The root element's own height, not scrollHeight (never less than the frame's current height).
    if (doc && doc.documentElement) frame.style.height = `${Math.ceil(doc.documentElement.getBoundingClientRect().height) + 2}px`;
  };
  frame.addEventListener("load", fit);
  if (frame.contentDocument && frame.contentDocument.readyState === "complete") fit();
  // A narrower window wraps the report's text: measure again.
  let pending = null;
  window.addEventListener("resize", () => { clearTimeout(pending); pending = setTimeout(fit, 150); });
}

const status = document.getElementById("report-status");
if (status) {
  const known = Number(status.dataset.count);
  setInterval(async () => {
    try {
      const response = await fetch(status.dataset.url, { headers: { accept: "application/json" } });
      if (response.ok && (await response.json()).submitted !== known) location.reload();
    } catch {
      // Offline for a moment: try again on the next tick.
    }
  }, 10000);
}
