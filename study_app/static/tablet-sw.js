// The tablet page's service worker (served as /tablet-sw.js, scope /t): it keeps a copy of the page
// and of every file it loads, so that reloading the tablet without a network shows the page (with
// its offline notice and the answers kept in localStorage) instead of the browser's "No internet".
//
// Network first, always: online, the tablet gets the server's page and files as ever, and each good
// reply refreshes the copy; the copy is used only when the network fails (or gives no answer within
// NETWORK_WAIT_MS: a dead Wi-Fi link can hang for minutes). Nothing else is touched: the API, the
// socket and the answers' PUTs go to the network as before (the page queues what fails).
// The page it keeps embeds the state of its last load; the page itself keeps the newer state it was
// shown since (tablet-store.js), and uses whichever is newer.

const CACHE = "study-app-tablet-v1";
const PAGE = "/t";
const FILES = [
  "/static/app.css",
  "/static/tablet.css",
  "/static/confirm.js",
  "/static/socket.js",
  "/static/tablet.js",
  "/static/tablet-network.js",
  "/static/tablet-store.js",
  "/static/tablet-view.js",
];
const NETWORK_WAIT_MS = 5000;

self.addEventListener("install", (event) => {
  // The page is fetched once more here, so that a tablet that goes offline right after its first
  // load (before any reload put the page in the cache) still has it.
  event.waitUntil(caches.open(CACHE).then((cache) => cache.addAll([PAGE, ...FILES])).then(() => self.skipWaiting()));
});

self.addEventListener("activate", (event) => {
  event.waitUntil((async () => {
    for (const name of await caches.keys()) if (name !== CACHE) await caches.delete(name);
    await self.clients.claim();
  })());
});

self.addEventListener("fetch", (event) => {
  const request = event.request;
  if (request.method !== "GET") return;
  const url = new URL(request.url);
  if (url.origin !== self.location.origin) return;
  if (request.mode === "navigate" && url.pathname === PAGE) {
    event.respondWith(networkFirst(request, PAGE)); // /t?layout=paged too: one copy of the page
  } else if (FILES.includes(url.pathname)) {
    event.respondWith(networkFirst(request, url.pathname));
  }
});

async function networkFirst(request, key) {
  const cache = await caches.open(CACHE);
  const network = fetch(request).then((response) => {
    if (response.ok) cache.put(key, response.clone());
    return response;
  });
  network.catch(() => {}); // a failure after the copy was served is nobody's concern
  let timer;
  const slow = new Promise((resolve) => { timer = setTimeout(resolve, NETWORK_WAIT_MS, null); });
  try {
    const first = await Promise.race([network, slow]);
    if (first) return first;
    return (await cache.match(key)) || (await network); // too slow: the copy, else keep waiting
  } catch (error) {
    const copy = await cache.match(key);
    if (copy) return copy;
    throw error; // never loaded online: the browser's own error, as without a service worker
  } finally {
    clearTimeout(timer);
  }
}
