// The index of the caller's sessions, each linked to its live view.
"use strict";

const viewOf = (id) => `/v1/sessions/${encodeURIComponent(id)}/view`;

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
  const body = document.querySelector("#sessions tbody");
  body.replaceChildren(...r.body.sessions.map((s) => {
    const tr = document.createElement("tr");
    tr.dataset.sessionId = s.session_id;
    const link = document.createElement("a");
    link.href = viewOf(s.session_id);
    link.textContent = s.session_id.slice(0, 12) + "...";
    const first = document.createElement("td");
    first.appendChild(link);
    tr.appendChild(first);
    [s.category, s.method, s.status, s.nodes, s.calls,
      new Date(s.last_used * 1000).toLocaleTimeString()].forEach((text) => {
      const td = document.createElement("td");
      td.textContent = String(text);
      tr.appendChild(td);
    });
    return tr;
  }));
  const newest = r.body.sessions.find((s) => s.status === "active");
  const follow = document.getElementById("follow");
  follow.href = newest ? viewOf(newest.session_id) + "#follow" : "#";
  setConnection(`${r.body.count} sessions, updated at ${new Date().toLocaleTimeString()}`);
  return 2000;
}

pollForever(refresh, 3000);
