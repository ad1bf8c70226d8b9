// The tablet's local answer store: every tap is kept in localStorage before it is sent, so a dropped
// network or a reload loses nothing. One store per open response, under the same keys as ever (a
// tablet upgraded mid-questionnaire still finds its queued answers):
//   study_app.tablet.v1.response.<id>  {responseId, submissionId, answers: {key: {value, rev, at}},
//                                       queue: [keys not yet sent, in order], page, submitting}
//   study_app.tablet.v1.layout         the layout chosen for this tablet ("list" or "paged")
//   study_app.tablet.v1.language       the last questionnaire's language (for the waiting screen)
//   study_app.tablet.v1.state          the last state the page showed (for a reload without network)
const STORE_PREFIX = "study_app.tablet.v1.response.";
const LAYOUT_KEY = "study_app.tablet.v1.layout";
const LANGUAGE_KEY = "study_app.tablet.v1.language";
const STATE_KEY = "study_app.tablet.v1.state";

export function saveState(state) {
  try {
    localStorage.setItem(STATE_KEY, JSON.stringify(state));
  } catch {
    // full or private mode: an offline reload then shows the page's own (older) state
  }
}

export function loadState() {
  try {
    return JSON.parse(localStorage.getItem(STATE_KEY) || "null");
  } catch {
    return null;
  }
}

export function chooseLayout(boot) {
  try {
    if (boot.layout_forced) localStorage.setItem(LAYOUT_KEY, boot.layout);
    return localStorage.getItem(LAYOUT_KEY) || boot.layout;
  } catch {
    return boot.layout;
  }
}

export function loadLanguage() {
  return localStorage.getItem(LANGUAGE_KEY) || "en";
}

export function saveLanguage(lang) {
  try {
    localStorage.setItem(LANGUAGE_KEY, lang);
  } catch {
    // private mode: the words just stay in the default language after a reload
  }
}

function storeKey(responseId) {
  return STORE_PREFIX + responseId;
}

export function loadStore(responseId) {
  try {
    return JSON.parse(localStorage.getItem(storeKey(responseId)) || "null");
  } catch {
    return null;
  }
}

export function saveStore(store) {
  localStorage.setItem(storeKey(store.responseId), JSON.stringify(store));
}

// Forget every kept response but `exceptId`'s (all of them without one).
export function dropStores(exceptId = null) {
  for (const key of Object.keys(localStorage)) {
    if (key.startsWith(STORE_PREFIX) && key !== (exceptId === null ? null : storeKey(exceptId))) {
      localStorage.removeItem(key);
    }
  }
}

// The kept store of this response, or a new one (with its own submission id).
export function openStore(responseId) {
  return loadStore(responseId) || {
    responseId,
    submissionId: newSubmissionId(),
    answers: {},
    queue: [],
    page: 0,
    submitting: false,
  };
}

function newSubmissionId() {
  // crypto.randomUUID needs a secure context; a lab LAN often serves plain HTTP.
  const bytes = new Uint8Array(16);
  crypto.getRandomValues(bytes);
  return Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
}

// Answers the server has and this tablet does not (or has older, and is not about to send).
export function mergeServerAnswers(store, serverAnswers) {
  for (const [key, answer] of Object.entries(serverAnswers || {})) {
    const mine = store.answers[key];
    if (!mine || (answer.rev > mine.rev && !store.queue.includes(key))) {
      store.answers[key] = { value: answer.value, rev: answer.rev, at: null };
    }
  }
}

// Record a tap and queue it for sending; false if it is the answer already given.
export function recordAnswer(store, key, value) {
  const previous = store.answers[key];
  if (previous && previous.value === value) return false; // tapping the chosen answer again changes nothing
  store.answers[key] = { value, rev: (previous ? previous.rev : 0) + 1, at: Date.now() };
  if (!store.queue.includes(key)) store.queue.push(key);
  saveStore(store); // on the tablet first: from here on a lost connection cannot lose it
  return true;
}

export function hasUnsent(store) {
  return store.queue.length > 0 || store.submitting;
}

export function answersPayload(store) {
  const answers = {};
  for (const [key, entry] of Object.entries(store.answers)) {
    answers[key] = { value: entry.value, rev: entry.rev, answered_at_ms: entry.at };
  }
  return answers;
}
