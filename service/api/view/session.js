// The live view of one session: polls /v1/sessions/{id}/live and draws it on a canvas.
"use strict";

// An address whose id is not valid percent-encoding names no session: said, not polled.
const sessionId = (() => {
  try { return decodeURIComponent(location.pathname.split("/")[3]); } catch (e) { return null; }
})();
// Read at each use: adding #follow to the address takes effect without a reload.
const following = () => new URLSearchParams(location.hash.slice(1)).has("follow");
const canvas = document.getElementById("canvas");
const ctx = canvas.getContext("2d");
const BODY_RADIUS_M = 0.18;
const HEADING_M = 0.6;
const RAY_M_PER_SCORE = 0.5;
const RAY_MIN_M = 0.15;
const RAY_MAX_M = 1.5;
const MAX_WIDTH_PX = 900; // the picture fits this box, keeping the world's proportions
const MAX_HEIGHT_PX = 760;
const MIN_SIDE_PX = 300;
const COLORS = {
  edge: "#5f5f5f", node: "#000000", open: "#1e82d7", best: "#00288c", closed: "#a0a0a0",
  goal: "#1ea01e", agent: "#c814aa", trail: "#e1afd7",
};

let etag = null;
let mapVersion = "";
let mapImage = null;
let mapPixelM = 0; // metres per pixel of mapImage
let shownId = "";

document.getElementById("session-id").textContent = sessionId === null ? "?" : shortId(sessionId);
document.getElementById("session-id").title = sessionId === null ? "" : sessionId;

function loadImage(image) {
  const img = new Image();
  img.src = "data:image/png;base64," + image.png;
  return img.decode().then(() => img);
}

function clamp(v, lo, hi) { return Math.min(hi, Math.max(lo, v)); }

// World rectangle to show: the map, and everything drawn outside it.
function extent(view) {
  const xs = [], ys = [];
  const add = (p) => { xs.push(p[0]); ys.push(p[1]); };
  if (view.map) {
    const [h, w] = view.map.shape, r = view.map.resolution_m, [ox, oy] = view.map.origin_xy;
    add([ox, oy]); add([ox + w * r, oy + h * r]);
  }
  view.nodes.forEach((n) => add(n.xy));
  view.trail.forEach(add);
  view.goals.forEach(add);
  view.path.forEach(add);
  if (view.pose) add(view.pose);
  if (!xs.length) { add([-2, -2]); add([2, 2]); }
  const m = RAY_MAX_M;
  return { x0: Math.min(...xs) - m, x1: Math.max(...xs) + m, y0: Math.min(...ys) - m, y1: Math.max(...ys) + m };
}

function draw(view) {
  const e = extent(view);
  const widthM = e.x1 - e.x0, heightM = e.y1 - e.y0;
  const s = Math.min(MAX_WIDTH_PX / widthM, MAX_HEIGHT_PX / heightM); // pixels per metre
  canvas.width = Math.max(MIN_SIDE_PX, Math.ceil(widthM * s));
  canvas.height = Math.max(MIN_SIDE_PX, Math.ceil(heightM * s));
  const X = (x) => (x - e.x0) * s;
  const Y = (y) => (e.y1 - y) * s;
  const line = (points, color, width) => {
    if (points.length < 2) return;
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.beginPath();
    points.forEach((p, i) => (i ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
    ctx.stroke();
  };
  const dot = (p, r, color) => {
    ctx.fillStyle = color; ctx.beginPath(); ctx.arc(X(p[0]), Y(p[1]), r, 0, 2 * Math.PI); ctx.fill();
  };

  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (view.map && mapImage) {
    const [ox, oy] = view.map.origin_xy, pm = mapPixelM;
    ctx.save();
    ctx.imageSmoothingEnabled = false;
    ctx.translate(X(ox), Y(oy));
    ctx.scale(s * pm, -s * pm); // image row 0 is the map's lowest y: flip it up
    ctx.drawImage(mapImage, 0, 0);
    ctx.restore();
  }
  line(view.trail, COLORS.trail, 2);
  const byId = new Map(view.nodes.map((n) => [n.id, n]));
  view.edges.forEach(([a, b]) => line([byId.get(a).xy, byId.get(b).xy], COLORS.edge, 1.5));

  const open = view.directions.filter((d) => d.open && d.score !== null);
  const best = open.reduce((b, d) => (b === null || d.score > b.score ? d : b), null);
  view.directions.forEach((d) => {
    const at = byId.get(d.node).xy;
    const length = d.open ? clamp(RAY_M_PER_SCORE * (d.score || 0), RAY_MIN_M, RAY_MAX_M) : RAY_MIN_M;
    const tip = [at[0] + length * Math.cos(d.heading_rad), at[1] + length * Math.sin(d.heading_rad)];
    const color = !d.open ? COLORS.closed : d === best ? COLORS.best : COLORS.open;
    line([at, tip], color, d.open ? 2 : 1);
    if (d.open) dot(tip, 2 + 3 * clamp((d.score || 0) / 3, 0, 1), color);
  });

  line(view.pose && view.path.length ? view.path : [], COLORS.goal, 2.5);
  view.goals.forEach((g) => dot(g, 3, COLORS.goal));

  view.nodes.forEach((n) => dot(n.xy, 4.5, COLORS.node));
  labelNodes(view, X, Y);

  if (view.pose) {
    const [x, y, h] = view.pose;
    ctx.strokeStyle = COLORS.agent; ctx.lineWidth = 2.5; ctx.beginPath();
    ctx.arc(X(x), Y(y), Math.max(5, BODY_RADIUS_M * s), 0, 2 * Math.PI); ctx.stroke();
    line([[x, y], [x + HEADING_M * Math.cos(h), y + HEADING_M * Math.sin(h)]], COLORS.agent, 2.5);
  }

  document.getElementById("node-count").textContent = String(view.nodes.length);
}

// Where a node's number may go, around its dot (pixels from the centre to the text's
// bottom-left corner), tried in turn; a label that fits nowhere is left out.
const LABEL_SPOTS = [[6, -5], [6, 15], [-6, -5], [-6, 15], [8, 5], [-8, 5], [-3, -8], [-3, 19],
  [12, -11], [12, 21], [-12, -11], [-12, 21]];
const LABEL_PX = 13;

const overlaps = (a, b) => a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h;

// Numbers the nodes without overlap: the newest node and the last answer's first, then newest
// first; each label goes to the first free spot around its dot (clear of every dot and label
// placed), or is left out. The boxes drawn are kept in the canvas's data-labels.
function labelNodes(view, X, Y) {
  const placed = view.nodes.map((n) => ({ x: X(n.xy[0]) - 5, y: Y(n.xy[1]) - 5, w: 10, h: 10 }));
  const dots = placed.length;
  const first = new Set([view.nodes.length - 1, view.last ? view.last.node : -1]);
  const order = [...view.nodes].reverse().sort((a, b) => first.has(b.id) - first.has(a.id));
  ctx.font = `bold ${LABEL_PX}px sans-serif`;
  ctx.lineJoin = "round";
  const drawn = [];
  order.forEach((n) => {
    const text = String(n.id), w = ctx.measureText(text).width;
    const cx = X(n.xy[0]), cy = Y(n.xy[1]);
    for (const [dx, dy] of LABEL_SPOTS) {
      const x = dx >= 0 ? cx + dx : cx + dx - w;
      const box = { x, y: cy + dy - LABEL_PX + 2, w, h: LABEL_PX };
      if (placed.some((other) => overlaps(box, other))) continue;
      ctx.strokeStyle = "#ffffff"; ctx.lineWidth = 3; ctx.strokeText(text, x, cy + dy);
      ctx.fillStyle = COLORS.node; ctx.fillText(text, x, cy + dy);
      placed.push(box);
      drawn.push({ id: n.id, ...box });
      break;
    }
  });
  canvas.dataset.labels = JSON.stringify(drawn);
  canvas.dataset.dots = String(dots);
}


const STATUS_NOTES = {
  active: "searching",
  stopped: "Policy Stop: the class is in sight",
  exhausted: "no open direction left",
};

// The title (the class and the start of the id) and the counters above the picture.
function counters(view) {
  const name = `${view.category} \u00b7 ${shortId(sessionId)}`;
  document.getElementById("title").textContent = view.category;
  document.title = `${name} \u00b7 live view`;
  const status = document.getElementById("status");
  status.textContent = view.status;
  status.className = "value status-" + view.status;
  document.getElementById("status-note").textContent = STATUS_NOTES[view.status] || "";
  document.getElementById("category").textContent = view.category;
  document.getElementById("steps").textContent = String(view.calls);
  const elapsed = view.created !== null && view.last_used !== null
    ? duration(view.last_used - view.created) : "-";
  document.getElementById("elapsed").textContent = elapsed;
  document.getElementById("travelled").textContent = `${view.travelled_m.toFixed(1)} m`;
}

function panel(view) {
  document.getElementById("method").textContent = view.method;
  document.getElementById("lambdas").textContent = view.lambdas.map((v) => fixed(v, 2)).join(", ");
  document.getElementById("heap-size").textContent = String(view.heap_size);
  const last = view.last;
  document.getElementById("last").textContent = !last ? "-"
    : last.action === "goal" ? `goal: node ${last.node}, direction ${last.direction}, score ${fixed(last.score)}`
    : last.action;
  let pathLength = 0;
  for (let i = 1; i < view.path.length; i++) {
    pathLength += Math.hypot(view.path[i][0] - view.path[i - 1][0], view.path[i][1] - view.path[i - 1][1]);
  }
  document.getElementById("path-note").textContent = view.path_note
    || (view.path.length ? `${view.path.length} waypoints, ${pathLength.toFixed(2)} m` : "-");

  const rows = view.directions.filter((d) => d.open && d.score !== null)
    .sort((a, b) => b.score - a.score).slice(0, 30);
  const body = document.querySelector("#directions tbody");
  body.replaceChildren(...rows.map((d) => {
    const tr = textRow([d.node, d.direction, fixed(d.score), fixed(d.value), fixed(d.detection),
      fixed(d.spatial), fixed(d.distance_m, 2)]);
    tr.dataset.node = d.node; tr.dataset.direction = d.direction; tr.dataset.score = d.score;
    return tr;
  }));
}

// Following: when this session is over, the newest active one of the caller's, if any.
async function newerSession() {
  const r = await getJson("/v1/sessions?limit=20");
  if (r.status !== 200) return null;
  const next = r.body.sessions.find((s) => s.status === "active" && s.session_id !== sessionId);
  return next ? next.session_id : null;
}

async function poll() {
  const query = mapVersion ? `?map_version=${mapVersion}` : "";
  const r = await getJson(`/v1/sessions/${encodeURIComponent(sessionId)}/live${query}`, etag);
  const now = new Date().toLocaleTimeString();
  if (r.status === 304) {
    setConnection(`up to date at ${now}`);
    return shownId === sessionId ? 500 : 2000;
  }
  if (r.status === 200) {
    const view = r.body;
    if (view.map && view.map.image) {
      mapImage = await loadImage(view.map.image);
      mapVersion = view.map.version;
      mapPixelM = view.map.image.pixel_m;
    } else if (!view.map) {
      mapImage = null;
      mapVersion = "";
    }
    etag = r.etag;
    shownId = sessionId;
    draw(view);
    counters(view);
    drawPanorama(view);
    panel(view);
    document.body.dataset.version = view.version;
    document.body.dataset.calls = String(view.calls);
    setConnection(`updated at ${now}`);
    if (following() && view.status !== "active") return await moveOn();
    return view.status === "active" ? 500 : 2000;
  }
  if (r.status === 401) {
    setConnection("this server asks for an API key", true);
    await askForKey();
    etag = null;
    return 0;
  }
  if (r.status === 404) {
    setConnection("this session has ended (or never was)", true);
    if (following()) return await moveOn();
    return 2000;
  }
  setConnection(errorText(r), true);
  return 2000;
}

async function moveOn() {
  const next = await newerSession();
  if (next) location.assign(`/v1/sessions/${encodeURIComponent(next)}/view#follow`);
  return 1000;
}

if (sessionId === null) {
  setConnection("this address names no session: its id is not valid percent-encoding", true);
} else {
  pollForever(poll, 2000);
}
