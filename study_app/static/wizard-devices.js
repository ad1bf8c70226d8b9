// The console's Devices panel: pairing a tablet, remote or camera page by the code it shows, as a
// fetch to POST /api/studies/{slug}/participants/{code}/devices. A form POST would reload the page,
// drop the wizard socket and so stop the robot mid-block; this updates the panel in place. The
// forms still work without JavaScript (they post to the pairing routes, which redirect back).
const csrf = () => document.querySelector('meta[name="csrf-token"]').content;

function say(kind, text, paired, error) {
  const status = document.getElementById(`wz-dev-${kind}`);
  status.textContent = text;
  if (paired !== undefined) status.dataset.paired = paired ? "1" : "0";
  status.dataset.state = error ? "error" : "ok";
}

// `url`: the JSON pairing route; `onPaired(answer)` after a pairing went through.
export function wirePairing(url, onPaired) {
  document.querySelectorAll("form.wz-pair").forEach((form) => {
    form.addEventListener("submit", async (event) => {
      event.preventDefault();
      const kind = form.dataset.kind;
      const input = form.elements.namedItem("pairing_code");
      const button = form.querySelector("button[type=submit]");
      button.disabled = true;
      say(kind, "pairing…");
      try {
        const response = await fetch(url, {
          method: "POST",
          headers: { "Content-Type": "application/json", Accept: "application/json", "X-CSRF-Token": csrf() },
          body: JSON.stringify({ kind, pairing_code: input.value }),
        });
        const answer = await response.json().catch(() => ({}));
        if (!response.ok) {
          say(kind, answer.detail || `Not paired (error ${response.status}).`, undefined, true);
          return;
        }
        const time = answer.paired_at ? answer.paired_at.slice(11, 16) : "";
        say(kind, `paired ${time} UTC · ${answer.message}`, true);
        input.value = "";
        onPaired(answer);
      } catch {
        say(kind, "The server did not answer: nothing was paired. Try again once the console is live.", undefined, true);
      } finally {
        button.disabled = false;
      }
    });
  });
}
