// What the robot saw: the newest node's 12 images (small JPEG thumbnails the server kept), each
// with its world heading, its value for the class and its detector score; the direction chosen
// for the goal is green, the directions already taken are grey.
"use strict";

const BASE64 = /^[A-Za-z0-9+/]*={0,2}$/;

// The direction of the panorama's node that the last answer chose (a goal) or stopped at, and
// what it did there: {direction, action} or null.
function chosenHere(view, node) {
  const last = view.last;
  if (!last || last.node !== node || last.direction < 0) return null;
  return { direction: last.direction, action: last.action };
}

function thumbnail(jpeg, direction) {
  if (!jpeg || !BASE64.test(jpeg)) {
    const none = document.createElement("div");
    none.className = "no-image";
    none.textContent = "no image";
    return none;
  }
  const img = document.createElement("img");
  img.alt = `the robot's image in direction ${direction}`;
  img.src = "data:image/jpeg;base64," + jpeg;
  return img;
}

function figure(pano, d, heading, open, chosen) {
  const fig = document.createElement("figure");
  const value = pano.values[d], det = pano.detections[d];
  fig.dataset.direction = String(d);
  fig.dataset.value = String(value);
  fig.dataset.detection = String(det);
  fig.classList.add(open ? "open" : "taken");
  if (chosen && chosen.direction === d) fig.classList.add(chosen.action === "stop" ? "found" : "chosen");
  if (det > 0) fig.classList.add("detected");
  const meter = document.createElement("meter");
  Object.assign(meter, { min: 0, max: 1, value: Math.min(1, Math.max(0, value)) });
  const caption = document.createElement("figcaption");
  const lines = [
    `${d} \u00b7 ${Math.round(((heading * 180) / Math.PI % 360 + 360) % 360)}\u00b0`,
    `value ${fixed(value, 3)}`,
    `det ${fixed(det, 2)}`,
    fig.classList.contains("chosen") ? "goal" : fig.classList.contains("found") ? "target seen"
      : open ? "" : "taken",
  ];
  lines.forEach((text, i) => {
    const line = document.createElement("span");
    line.className = i === 3 ? "mark" : "";
    line.textContent = text;
    caption.appendChild(line);
  });
  fig.append(thumbnail(pano.jpegs[d], d), meter, caption);
  return fig;
}

// Draws the panorama of the view's newest node into #panorama (empty before the first node).
function drawPanorama(view) {
  const pano = view.panorama;
  const box = document.getElementById("panorama");
  const title = document.getElementById("panorama-title");
  if (!pano) {
    title.textContent = "What the robot saw: nothing yet";
    box.replaceChildren();
    return;
  }
  const dirs = view.directions.filter((d) => d.node === pano.node);
  const chosen = chosenHere(view, pano.node);
  const elsewhere = view.last && view.last.action === "goal" && !chosen
    ? `; the goal is in node ${view.last.node}'s direction ${view.last.direction}` : "";
  title.textContent = `What the robot saw at node ${pano.node}`
    + (pano.jpegs.length ? "" : " (it sent values, not images)") + elsewhere;
  box.dataset.node = String(pano.node);
  box.replaceChildren(...dirs.map((d) =>
    figure(pano, d.direction, d.heading_rad, d.open, chosen)));
}
