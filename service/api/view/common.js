// Shared by the live view's pages: the API key (never in an address the server sees) and
// fetching JSON with it.
"use strict";

const KEY_STORAGE = "vlv-api-key";

// The fragment (#key=...&follow) is never sent to the server; take the key out of it, keep it
// in this tab's sessionStorage and drop it from the address bar.
const fragment = new URLSearchParams(location.hash.slice(1));
if (fragment.has("key")) {
  sessionStorage.setItem(KEY_STORAGE, fragment.get("key"));
  fragment.delete("key");
  const rest = fragment.toString().replace(/=(&|$)/g, "$1");
  history.replaceState(null, "", location.pathname + location.search + (rest ? "#" + rest : ""));
}

function authHeaders() {
  const key = sessionStorage.getItem(KEY_STORAGE);
  return key ? { Authorization: "Bearer " + key } : {};
}

// Shows a form asking for the key (made on first use, under the header); resolves once a key
// was entered.
function askForKey() {
  let form = document.getElementById("key-form");
  if (!form) {
    form = document.createElement("form");
    form.id = "key-form";
    const label = document.createElement("label");
    label.textContent = "This server asks for an API key: ";
    const field = document.createElement("input");
    Object.assign(field, { id: "key-input", type: "password", autocomplete: "off", spellcheck: false });
    label.appendChild(field);
    const button = document.createElement("button");
    button.type = "submit";
    button.textContent = "Use key";
    const hint = document.createElement("span");
    hint.className = "hint";
    hint.textContent = " kept in this tab only; or open the page with #key=... after its address";
    form.append(label, button, hint);
    document.querySelector("header").after(form);
  }
  const input = document.getElementById("key-input");
  form.hidden = false;
  input.focus();
  return new Promise((resolve) => {
    form.onsubmit = (event) => {
      event.preventDefault();
      if (input.value) {
        sessionStorage.setItem(KEY_STORAGE, input.value.trim());
        input.value = "";
        form.hidden = true;
        resolve();
      }
    };
  });
}

// GET a JSON resource: {status, etag, body, serverNow} (body null for 304, errors' envelopes
// parsed; serverNow: the server's clock from the Date header, in Unix seconds, else this one's).
async function getJson(url, etag) {
  const headers = { Accept: "application/json", ...authHeaders() };
  if (etag) headers["If-None-Match"] = etag;
  const response = await fetch(url, { headers, cache: "no-store" });
  let body = null;
  if (response.status !== 304) {
    try { body = await response.json(); } catch (e) { body = null; }
  }
  const date = Date.parse(response.headers.get("Date") || "");
  const serverNow = (Number.isFinite(date) ? date : Date.now()) / 1000;
  return { status: response.status, etag: response.headers.get("ETag"), body, serverNow };
}

// A number with this many digits, or a dash for none.
const fixed = (v, digits = 3) => (v === null || v === undefined ? "-" : Number(v).toFixed(digits));

// "1 session", "3 sessions".
const plural = (n, word) => `${n} ${word}${n === 1 ? "" : "s"}`;

// A duration for a person: "42 s", "3 min 05 s", "2 h 07 min".
function duration(seconds) {
  const s = Math.max(0, Math.round(seconds));
  const pad = (v) => String(v).padStart(2, "0");
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${pad(s % 60)} s`;
  return `${Math.floor(s / 3600)} h ${pad(Math.floor((s % 3600) / 60))} min`;
}

// A session's short name: the class it looks for and the start of its id.
const shortId = (id) => id.slice(0, 8);

// A table row of text cells (never markup: session data is shown as text only).
function textRow(cells) {
  const tr = document.createElement("tr");
  cells.forEach((text) => {
    const td = document.createElement("td");
    td.textContent = String(text);
    tr.appendChild(td);
  });
  return tr;
}

function setConnection(text, isError) {
  const el = document.getElementById("connection");
  el.textContent = text;
  el.className = isError ? "error" : "muted";
}

function errorText(result) {
  const e = result.body && result.body.error;
  return e ? `${result.status} ${e.code}: ${e.message}` : `HTTP ${result.status}`;
}

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

// Runs step() for as long as the page is open; step resolves to how long to wait before the
// next run. A step that throws (the server unreachable) is retried after failWaitMs.
async function pollForever(step, failWaitMs) {
  for (;;) {
    let wait;
    try {
      wait = await step();
    } catch (err) {
      setConnection(`server unreachable (${err.message}); retrying`, true);
      wait = failWaitMs;
    }
    await sleep(wait);
  }
}
