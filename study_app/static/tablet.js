// The participant tablet (/t): pairing code, waiting screen, questionnaire. No build step, no CDN.
//
// Never lose an answer: every tap is written to localStorage first (tablet-store.js), then sent
// (tablet-network.js: PUT, one item at a time, in order). A send that fails stays queued and is
// retried when the network returns; the page says it is offline meanwhile. A reload resumes from
// localStorage merged with what the server has. Submitting carries a submission id made on this
// tablet once per questionnaire, so a double tap or a resend after reconnecting stores one response.
// The screens are drawn by tablet-view.js; this module holds what is open and wires the three.
import {
  chooseLayout, dropStores, loadLanguage, mergeServerAnswers, openStore, recordAnswer, saveStore,
} from "/static/tablet-store.js";
import { createSync } from "/static/tablet-network.js";
import * as view from "/static/tablet-view.js";

const boot = JSON.parse(document.getElementById("tablet-boot").textContent);
const $ = (id) => document.getElementById(id);

// current: {responseId, instrument, partNumber, index, count, store} while a questionnaire is open.
const tablet = { current: null, layout: chooseLayout(boot), online: navigator.onLine };

function setOnline(flag) {
  tablet.online = flag;
  view.showOffline(!flag);
  if (tablet.current && tablet.current.store.submitting) view.showSending();
}

const sync = createSync({
  current: () => tablet.current,
  setOnline,
  applyState,
  itemRejected: view.showItemError,
  closed() { tablet.current = null; },
  sending: view.showSending,
  submitted() {
    tablet.current = null;
    view.show("waiting");
  },
  submitRejected(store, body) {
    store.submitting = false;
    saveStore(store);
    view.renderQuestionnaire();
    view.show("questionnaire");
    if (body.missing) view.flagMissing(body.missing);
    else if (body.item) {
      delete store.answers[body.item];
      saveStore(store);
      view.flagMissing([body.item]);
      view.showItemError(body.item, body.reason);
    }
  },
});

function applyState(state) {
  view.clearExpiry();
  if (state.state === "unpaired") {
    tablet.current = null;
    view.showUnpaired(state, sync.fetchState);
    return;
  }
  if (state.state === "waiting") {
    tablet.current = null;
    dropStores(); // nothing is open, so everything kept here was submitted
    view.show("waiting");
    return;
  }
  const current = tablet.current;
  if (current && current.responseId === state.response_id) {
    mergeServerAnswers(current.store, state.answers);
    saveStore(current.store);
    if (!current.store.submitting) view.refreshValues();
    return;
  }
  openQuestionnaire(state);
}

function openQuestionnaire(state) {
  dropStores(state.response_id);
  const store = openStore(state.response_id);
  mergeServerAnswers(store, state.answers);
  saveStore(store);
  tablet.current = {
    responseId: state.response_id,
    instrument: state.instrument,
    partNumber: state.part_number,
    index: state.questionnaire_index,
    count: state.questionnaire_count,
    store,
  };
  view.setLanguage(state.instrument.language);
  if (store.submitting) {
    view.showSending();
    sync.trySubmit();
    return;
  }
  view.renderQuestionnaire();
  view.show("questionnaire");
  if (store.queue.length) sync.flush();
}

function answer(key, value) {
  if (!recordAnswer(tablet.current.store, key, value)) return;
  view.showAnswered(key);
  sync.flush();
}

$("q-form").addEventListener("submit", (event) => {
  event.preventDefault();
  const current = tablet.current;
  if (!current || current.store.submitting) return; // a second tap while sending changes nothing
  if (tablet.layout === "paged" && current.store.page < current.instrument.items.length - 1) {
    $("q-next").click(); // Enter on an item's answer moves on, as Next does
    return;
  }
  const missing = current.instrument.items.filter(view.missingItem).map((item) => item.key);
  if (missing.length) {
    view.flagMissing(missing);
    return;
  }
  current.store.submitting = true;
  saveStore(current.store);
  sync.trySubmit();
});

$("q-next").addEventListener("click", () => {
  const current = tablet.current;
  const item = current.instrument.items[current.store.page];
  if (view.missingItem(item)) {
    view.flagMissing([item.key]);
    return;
  }
  view.hideMissing();
  view.goToPage(current.store.page + 1);
});
$("q-prev").addEventListener("click", () => view.goToPage(Math.max(0, tablet.current.store.page - 1)));

// ---------------------------------------------------------------------------------------------- start

view.bind(tablet, answer);
history.replaceState(null, "", location.pathname); // no history entries: "back" cannot reach answers
view.setLanguage(loadLanguage());
setOnline(navigator.onLine);
applyState(boot.state);
sync.connect();
