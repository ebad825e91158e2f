// The index of the caller's sessions, each linked to its live view.
"use strict";

const viewOf = (id) => `/v1/sessions/${encodeURIComponent(id)}/view`;

// One session's row: its short id (linked), class, status, steps, nodes, method, age and the
// time since its last call, all as text.
function sessionRow(s, now) {
  const tr = textRow([s.category, s.status, s.calls, s.nodes, s.method,
    duration(now - s.created), s.calls ? duration(now - s.last_used) + " ago" : "-"]);
  tr.dataset.sessionId = s.session_id;
  tr.cells[1].className = "status-" + s.status;
  const link = document.createElement("a");
  link.href = viewOf(s.session_id);
  link.textContent = shortId(s.session_id);
  link.title = s.session_id;
  const first = document.createElement("td");
  first.className = "mono";
  first.appendChild(link);
  tr.prepend(first);
  return tr;
}

async function refresh() {
  const r = await getJson("/v1/sessions?limit=200");
  if (r.status === 401) {
    setConnection("this server asks for an API key", true);
    await askForKey();
    return 0;
  }
  if (r.status === 403 && r.body && r.body.error && r.body.error.code === "LISTING_DISABLED") {
    // Not a failure to retry soon: the server's operator keeps the list closed, and says why.
    setConnection(r.body.error.message, true);
    document.getElementById("follow").hidden = true;
    return 30000;
  }
  if (r.status !== 200) {
    setConnection(errorText(r), true);
    return 3000;
  }
  const { sessions, count } = r.body;
  document.querySelector("#sessions tbody").replaceChildren(
    ...sessions.map((s) => sessionRow(s, r.serverNow)));
  const newest = sessions.find((s) => s.status === "active");
  const follow = document.getElementById("follow");
  follow.href = newest ? viewOf(newest.session_id) + "#follow" : "#";
  const shown = sessions.length < count ? `, the ${sessions.length} most recent shown` : "";
  const what = count ? plural(count, "session") + shown : "no sessions yet";
  setConnection(`${what}; updated at ${new Date().toLocaleTimeString()}`);
  return 2000;
}

pollForever(refresh, 3000);
