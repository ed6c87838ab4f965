// CovCon mission console: plain browser JavaScript, no build step, no external assets.
"use strict";

const API = "/api";
const $ = (id) => document.getElementById(id);
const COLORS = ["#2563eb", "#dc2626", "#16a34a", "#9333ea", "#ea580c", "#0891b2", "#ca8a04",
  "#db2777", "#4b5563", "#65a30d", "#7c3aed", "#0d9488"];

let current = null;      // selected run id
let ws = null;           // its stream
let state = null;        // latest streamed state
let cells = null;        // latest cells payload
let history = { t: [], H: [], d: [] };
let drag = null;         // peak being dragged: {index, mean}
let viewOn = false;      // the server runs the 3D view (Viser)

async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["content-type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(API + path, opts);
  const text = await r.text();
  const data = text ? JSON.parse(text) : null;
  if (!r.ok) {
    const d = data && data.detail;
    const msg = Array.isArray(d) ? d.map((e) => `${(e.loc || []).join(".")}: ${e.msg}`).join("; ")
      : (d || r.statusText);
    throw new Error(`${r.status} ${msg}`);
  }
  return data;
}

function say(id, text) { $(id).textContent = text || ""; }

// --- presets, scenarios, runs ---------------------------------------------------------------
async function loadPresets() {
  const presets = await api("GET", "/presets");
  for (const sel of [$("preset"), $("sweep-preset")]) {
    sel.innerHTML = presets.map((p) => `<option value="${p.id}">${p.id} (${p.agents} agents, ${p.kind})</option>`).join("");
  }
}

async function loadStored(selectId) {
  const rows = await api("GET", "/scenarios");
  $("stored").innerHTML = `<option value="">—</option>` +
    rows.map((s) => `<option value="${s.id}">${s.name} (${s.id})</option>`).join("");
  if (selectId) $("stored").value = selectId;
}

$("upload").addEventListener("change", async (ev) => {
  const file = ev.target.files[0];
  if (!file) return;
  const text = await file.text();
  const format = /\.json$/i.test(file.name) ? "json" : "yaml";
  try {
    const out = await api("POST", "/scenarios", { content: text, format, name: file.name });
    await loadStored(out.id);
    say("create-msg", `stored ${out.name}`);
  } catch (e) { say("create-msg", e.message); }
});

$("create").addEventListener("click", async () => {
  const body = { seed: Number($("seed").value) || 0 };
  const sp = $("speed").value;
  body.speed = sp === "max" ? "max" : Number(sp);
  if ($("stored").value) body.scenario_id = $("stored").value; else body.preset = $("preset").value;
  try {
    const run = await api("POST", "/runs", body);
    say("create-msg", "");
    await refreshRuns();
    select(run.id);
  } catch (e) { say("create-msg", e.message); }
});

async function refreshRuns() {
  let runs;
  try { runs = await api("GET", "/runs"); $("conn").textContent = "online"; }
  catch (e) { $("conn").textContent = "offline"; return; }
  const body = $("runs").querySelector("tbody");
  body.innerHTML = runs.slice().reverse().map((r) =>
    `<tr data-id="${r.id}" class="${r.id === current ? "sel" : ""}"><td>${r.id.slice(0, 6)}</td>` +
    `<td>${r.name}</td><td><span class="badge ${r.status}">${r.status}</span></td>` +
    `<td>${r.t.toFixed(2)}</td><td>${r.steps}</td></tr>`).join("");
  for (const tr of body.querySelectorAll("tr")) tr.onclick = () => select(tr.dataset.id);
  if (!current && runs.length) select(runs[runs.length - 1].id);
}

// --- the selected run -----------------------------------------------------------------------
function select(id) {
  if (id === current && ws) return;
  current = id;
  state = null; cells = null;
  history = { t: [], H: [], d: [] };
  if (ws) ws.close();
  $("run-title").textContent = id;
  $("exp-metrics").href = `${API}/runs/${id}/metrics?format=csv`;
  $("exp-traj").href = `${API}/runs/${id}/trajectory?format=csv`;
  $("exp-events").href = `${API}/runs/${id}/events`;
  api("GET", `/runs/${id}/metrics`).then((rows) => {
    for (const m of rows) pushHistory(m.t, m.H, m.min_pairwise_distance);
  }).catch(() => {});
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}${API}/runs/${id}/stream`);
  ws.onmessage = (ev) => onState(JSON.parse(ev.data));
  ws.onclose = () => { if (current === id) ws = null; };
  api("GET", `/runs/${id}/state`).then(onState).catch(() => {});
  if (viewOn) api("PUT", "/view", { run_id: id }).catch(() => {});  // the 3D view follows
  for (const tr of $("runs").querySelectorAll("tr")) tr.classList.toggle("sel", tr.dataset.id === id);
}

function pushHistory(t, H, d) {
  const h = history;
  if (h.t.length && t <= h.t[h.t.length - 1]) {
    if (t < h.t[h.t.length - 1]) { h.t = []; h.H = []; h.d = []; } else return;  // reset
  }
  h.t.push(t); h.H.push(H); h.d.push(d);
  if (h.t.length > 5000) { h.t.shift(); h.H.shift(); h.d.shift(); }
}

function onState(s) {
  if (!s || s.run_id !== current) return;
  state = s;
  pushHistory(s.t, s.H, s.metrics.min_pairwise_distance);
  $("run-status").textContent = s.status;
  $("run-status").className = `badge ${s.status}`;
  $("t-now").textContent = `t = ${s.t.toFixed(2)} s, H = ${s.H == null ? "—" : s.H.toPrecision(5)}`;
  if (document.activeElement !== $("kind")) $("kind").value = s.partition.kind;
  if (document.activeElement !== $("run-speed")) $("run-speed").value = String(s.speed);
  // a run that cannot keep its pace says so rather than starving the operator's commands
  $("pace").textContent = s.status === "running" && s.achieved_speed != null && s.speed !== "max"
    ? `${s.achieved_speed.toFixed(2)}x achieved${s.lag_s > 0.5 ? `, ${s.lag_s.toFixed(1)} s behind` : ""}`
    : (s.stepping ? `${s.stepping} steps to go` : "");
  drawField();
  chart($("chart-h"), history.t, history.H, "H", "#2563eb");
  chart($("chart-d"), history.t, history.d, "min distance (m)", "#dc2626");
  agentTable();
}

async function refreshCells() {
  if (!current) return;
  try { cells = await api("GET", `/runs/${current}/cells?max_pixels=140`); } catch (e) { cells = null; }
  drawField();
}

for (const b of document.querySelectorAll("button[data-cmd]")) {
  b.addEventListener("click", async () => {
    if (!current) return;
    try { await api("POST", `/runs/${current}/${b.dataset.cmd}`); say("run-msg", ""); refreshRuns(); }
    catch (e) { say("run-msg", e.message); }
  });
}
$("step").addEventListener("click", async () => {
  try { await api("POST", `/runs/${current}/step`, { steps: 1 }); say("run-msg", ""); }
  catch (e) { say("run-msg", e.message); }
});
$("run-speed").addEventListener("change", async () => {
  const v = $("run-speed").value;
  try { await api("PUT", `/runs/${current}/speed`, { speed: v === "max" ? "max" : Number(v) }); say("run-msg", ""); }
  catch (e) { say("run-msg", e.message); }
});
$("kind").addEventListener("change", async () => {
  try { await api("PUT", `/runs/${current}/partition`, { kind: $("kind").value }); say("run-msg", ""); }
  catch (e) { say("run-msg", e.message); }
});

// --- the field view -------------------------------------------------------------------------
function frame() {
  const poly = state.field.polygon;
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const [x, y] of poly) { x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y); }
  const c = $("field");
  const pad = 16, s = Math.min((c.width - 2 * pad) / (x1 - x0), (c.height - 2 * pad) / (y1 - y0));
  return {
    s, x0, y0,
    px: (x, y) => [pad + (x - x0) * s, c.height - pad - (y - y0) * s],
    world: (u, v) => [x0 + (u - pad) / s, y0 + (c.height - pad - v) / s],
  };
}

function drawField() {
  const c = $("field"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!state) return;
  const f = frame();
  const index = Object.fromEntries(state.agents.map((a, i) => [a.id, i]));
  if (cells && cells.labels) {           // raster cells: a coloured pixel per label
    const [ex0, ey0, ex1, ey1] = cells.extent;
    const rows = cells.labels, ny = rows.length, nx = rows[0].length;
    const dw = (ex1 - ex0) / nx, dh = (ey1 - ey0) / ny;
    for (let iy = 0; iy < ny; iy++) {
      for (let ix = 0; ix < nx; ix++) {
        const l = rows[iy][ix];
        if (l === -2) continue;
        const [u, v] = f.px(ex0 + ix * dw, ey0 + (iy + 1) * dh);
        g.fillStyle = l < 0 ? "#d1d5db" : COLORS[index[cells.agents[l]] % COLORS.length] + "33";
        g.fillRect(u, v, dw * f.s + 0.6, dh * f.s + 0.6);
      }
    }
  } else if (cells && cells.polygons) {  // exact cells
    cells.polygons.forEach((p, k) => {
      if (!p.length) return;
      g.beginPath();
      p.forEach(([x, y], j) => { const [u, v] = f.px(x, y); j ? g.lineTo(u, v) : g.moveTo(u, v); });
      g.closePath();
      g.fillStyle = COLORS[index[cells.agents[k]] % COLORS.length] + "33";
      g.fill();
      g.strokeStyle = "#64748b"; g.lineWidth = 0.8; g.stroke();
    });
  }
  const outline = (pts, fill) => {
    g.beginPath();
    pts.forEach(([x, y], j) => { const [u, v] = f.px(x, y); j ? g.lineTo(u, v) : g.moveTo(u, v); });
    g.closePath();
    if (fill) { g.fillStyle = fill; g.fill(); }
    g.strokeStyle = "#111827"; g.lineWidth = 1.5; g.stroke();
  };
  outline(state.field.polygon);
  for (const ob of state.field.obstacles) outline(ob, "#4b5563");
  state.peaks.forEach((pk, k) => {       // priority peaks: draggable
    const m = drag && drag.index === k ? drag.mean : pk.mean;
    const [u, v] = f.px(m[0], m[1]);
    g.beginPath(); g.arc(u, v, Math.max(6, pk.sigma * f.s), 0, 2 * Math.PI);
    g.strokeStyle = "#f59e0b"; g.lineWidth = 2; g.stroke();
  });
  state.agents.forEach((a, i) => {
    const col = COLORS[i % COLORS.length];
    const [u, v] = f.px(a.p[0], a.p[1]);
    const [cu, cv] = f.px(a.centroid[0], a.centroid[1]);
    g.strokeStyle = col; g.setLineDash([3, 3]); g.beginPath(); g.moveTo(u, v); g.lineTo(cu, cv); g.stroke();
    g.setLineDash([]);
    if (a.uncertainty > 0) {
      g.beginPath(); g.arc(u, v, a.uncertainty * f.s, 0, 2 * Math.PI);
      g.strokeStyle = "#dc262688"; g.stroke();
    }
    g.fillStyle = a.mode === "hold" ? "#9ca3af" : col;
    g.beginPath(); g.arc(u, v, 5, 0, 2 * Math.PI); g.fill();
    g.fillStyle = "#111827"; g.fillText(a.id, u + 6, v - 6);
    g.strokeStyle = "#111827"; g.strokeRect(cu - 2, cv - 2, 4, 4);
  });
}

$("field").addEventListener("mousedown", (ev) => {
  if (!state || !state.peaks.length) return;
  const f = frame(), r = $("field").getBoundingClientRect();
  const u = (ev.clientX - r.left) * $("field").width / r.width;
  const v = (ev.clientY - r.top) * $("field").height / r.height;
  state.peaks.forEach((pk, k) => {
    const [pu, pv] = f.px(pk.mean[0], pk.mean[1]);
    if (Math.hypot(pu - u, pv - v) < 14) drag = { index: k, mean: pk.mean.slice() };
  });
});
$("field").addEventListener("mousemove", (ev) => {
  if (!drag) return;
  const f = frame(), r = $("field").getBoundingClientRect();
  drag.mean = f.world((ev.clientX - r.left) * $("field").width / r.width,
    (ev.clientY - r.top) * $("field").height / r.height);
  drawField();
});
window.addEventListener("mouseup", async () => {
  if (!drag) return;
  const peaks = state.peaks.map((pk, k) => ({ ...pk, mean: k === drag.index ? drag.mean : pk.mean }));
  drag = null;
  try { await api("PUT", `/runs/${current}/density`, { peaks }); say("run-msg", ""); refreshCells(); }
  catch (e) { say("run-msg", e.message); }
});

// --- agents ---------------------------------------------------------------------------------
let agentEditing = false;
function agentTable() {
  if (agentEditing) return;
  const body = $("agents").querySelector("tbody");
  body.innerHTML = state.agents.map((a) =>
    `<tr data-id="${a.id}"><td>${a.id}</td><td>${a.model}</td><td>${a.source}</td>` +
    `<td><input type="range" min="0" max="1" step="0.05" value="${a.health}" data-f="health"> ${a.health.toFixed(2)}</td>` +
    `<td><input type="checkbox" data-f="faulty" ${a.faulty ? "checked" : ""}> ${a.delay.toFixed(2)}</td>` +
    `<td>${a.mode}</td><td>${a.last_seen ? new Date(a.last_seen * 1000).toLocaleTimeString() : "—"}</td>` +
    `<td><button data-f="${a.mode === "hold" ? "resume" : "hold"}">${a.mode === "hold" ? "resume" : "hold"}</button></td></tr>`).join("");
  for (const el of body.querySelectorAll("[data-f]")) {
    const id = el.closest("tr").dataset.id;
    el.addEventListener("pointerdown", () => { agentEditing = true; });
    el.addEventListener("change", () => edit(id, el));
    if (el.tagName === "BUTTON") el.addEventListener("click", () => edit(id, el));
  }
}

async function edit(id, el) {
  agentEditing = false;
  const f = el.dataset.f;
  try {
    if (f === "health") await api("PATCH", `/runs/${current}/agents/${id}`, { health: Number(el.value) });
    else if (f === "faulty") await api("PATCH", `/runs/${current}/agents/${id}`, { faulty: el.checked, delay: el.checked ? 0.5 : 0 });
    else await api("POST", `/runs/${current}/agents/${id}/${f}`);
    say("run-msg", "");
  } catch (e) { say("run-msg", e.message); }
}

// --- charts ---------------------------------------------------------------------------------
function chart(canvas, xs, ys, label, color, band) {
  const g = canvas.getContext("2d"), W = canvas.width, Hh = canvas.height, pad = 28;
  g.clearRect(0, 0, W, Hh);
  g.fillStyle = "#374151"; g.fillText(label, pad, 10);
  const pts = xs.map((x, i) => [x, ys[i]]).filter(([x, y]) => y != null && isFinite(y));
  if (pts.length < 2) return;
  let xmin = pts[0][0], xmax = pts[pts.length - 1][0], ymin = Infinity, ymax = -Infinity;
  for (const [, y] of pts) { ymin = Math.min(ymin, y); ymax = Math.max(ymax, y); }
  if (band) for (let i = 0; i < pts.length; i++) { ymax = Math.max(ymax, ys[i] + band[i]); ymin = Math.min(ymin, ys[i] - band[i]); }
  if (ymax === ymin) ymax = ymin + 1;
  const X = (x) => pad + (x - xmin) / (xmax - xmin || 1) * (W - pad - 6);
  const Y = (y) => Hh - 14 - (y - ymin) / (ymax - ymin) * (Hh - 30);
  g.strokeStyle = "#e5e7eb"; g.strokeRect(pad, 16, W - pad - 6, Hh - 30);
  g.fillStyle = "#6b7280";
  g.fillText(ymax.toPrecision(3), 0, 22); g.fillText(ymin.toPrecision(3), 0, Hh - 14);
  g.fillText(`${xmax.toFixed(1)} s`, W - 40, Hh - 2);
  if (band) {
    g.fillStyle = color + "33"; g.beginPath();
    pts.forEach(([x], i) => { const u = X(x), v = Y(ys[i] + band[i]); i ? g.lineTo(u, v) : g.moveTo(u, v); });
    for (let i = pts.length - 1; i >= 0; i--) g.lineTo(X(pts[i][0]), Y(ys[i] - band[i]));
    g.fill();
  }
  g.strokeStyle = color; g.lineWidth = 1.5; g.beginPath();
  pts.forEach(([x, y], i) => { i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)); });
  g.stroke();
}

// --- sweeps ---------------------------------------------------------------------------------
$("sweep-start").addEventListener("click", async () => {
  const body = { preset: $("sweep-preset").value, count: Number($("sweep-count").value) || 1 };
  const tf = Number($("sweep-tfinal").value);
  if (tf > 0) body.t_final = tf;
  try {
    const sw = await api("POST", "/sweeps", body);
    say("sweep-msg", "");
    pollSweep(sw.id);
  } catch (e) { say("sweep-msg", e.message); }
});

async function pollSweep(id) {
  const sw = await api("GET", `/sweeps/${id}`);
  $("sweep-progress").value = sw.progress;
  if (sw.mean) chart($("sweep-chart"), sw.mean.t, sw.mean.mean_H, `mean H over ${sw.total} runs`, "#16a34a", sw.mean.std_H);
  if (sw.status === "running" || sw.status === "queued") setTimeout(() => pollSweep(id), 500);
  else say("sweep-msg", sw.status === "finished" ? `finished: ${sw.total} seeds` : `${sw.status}: ${sw.error || ""}`);
}

// --- the 3D view ----------------------------------------------------------------------------
async function loadView() {
  const cfg = await api("GET", "/config");
  if (!cfg.viser_url) {
    $("view3d").hidden = true;
    $("view-open").hidden = true;
    say("view-msg", "the 3D view is off (the server runs with --no-viser)");
    return;
  }
  viewOn = true;
  $("view3d").src = cfg.viser_url + "/";
  $("view-open").href = cfg.viser_url + "/";
  if (current) api("PUT", "/view", { run_id: current }).catch(() => {});
}

// --- start ----------------------------------------------------------------------------------
loadView().catch((e) => say("view-msg", e.message));
loadPresets().catch((e) => say("create-msg", e.message));
loadStored().catch(() => {});
refreshRuns();
setInterval(refreshRuns, 1000);
setInterval(refreshCells, 400);
