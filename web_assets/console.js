// CovCon mission console, the entry module: plain browser JavaScript in ES modules, no build
// step, no external assets. It wires the panels (api, stream, field, charts, runs, agents,
// sweeps) with the one state object `app`; the selected run's state comes over its
// WebSocket stream (stream.js), everything else by REST (api.js).
import { API, api, askToken, command, hooks, mayAsk, token } from "./api.js";
import { History } from "./charts.js";
import { $, el, say, setClass, setOptions, setText, showValue } from "./dom.js";
import { dragPeaks, drawField } from "./field.js";
import { FieldLayers } from "./layers.js";
import { Replay, ViewFollower } from "./replay.js";
import { markSelected, showRuns } from "./runs.js";
import { showAgents } from "./agents.js";
import { Link } from "./stream.js";
import { wireSweeps } from "./sweeps.js";

export const REFRESH_MS = { runs: 1000 };  // the runs list's refresh (?refresh=ms sets it)

const app = {
  run: null,             // the selected run's id
  state: null,           // its newest state
  cells: null,           // its cells, drawn under the state
  cellsFor: null,        // what they were fetched for: {key, run, step}
  cellsBusy: false,      // a /cells request is on its way
  history: new History(),
  drag: null,            // the peak being dragged: {index, mean}
  vocab: null,           // GET /api/vocabulary
  viewOn: false,         // the server runs the 3D view (Viser)
  link: null,
  layers: null,          // the field's layers (layers.js): toggles, density, maps, trails
  replay: null,          // looking back (replay.js): the slider and the frame shown
  view: null,            // what the 3D view is asked to show (replay.js ViewFollower)
  parent: null,          // a fork's parent's history (its H(t) drawn under the fork's)
};
window.covcon = app;     // for a look from the browser's tools (and the tests)

const shown = (v) => String(v);
const sendSpeed = (v) => (v === "max" ? "max" : Number(v));

// --- the choices, from GET /api/vocabulary ------------------------------------------------------
async function loadVocabulary() {
  const v = await api("GET", "/vocabulary");
  app.vocab = v;
  setOptions($("kind"), v.partition_kinds.map((k) => ({
    value: k.name, text: k.name, title: `${k.label} ${k.equation}` })));
  setOptions($("law"), v.laws.map((l) => ({ value: l.name, text: l.name, title: l.label })));
  $("law").parentElement.title = v.laws.map((l) => `${l.name}: ${l.label}`).join("; ");
  const speeds = v.speeds.map((s) => ({ value: shown(s), text: shown(s),
    title: s === "max" ? "as fast as the engine steps" : `${s} simulated s per wall s` }));
  setOptions($("speed"), speeds);
  if (speeds.some((s) => s.value === "1")) $("speed").value = "1";
  setOptions($("run-speed"), speeds);
  if (app.state) showState(app.state);
}

// --- presets, scenarios, runs ---------------------------------------------------------------
async function loadPresets() {
  const presets = await api("GET", "/presets");
  for (const sel of [$("preset"), $("sweep-preset")]) {
    setOptions(sel, presets.map((p) => ({ value: p.id, text: `${p.id} (${p.agents} agents, ${p.kind})` })));
  }
}

async function loadStored(selectId) {
  const rows = await api("GET", "/scenarios");
  setOptions($("stored"), [{ value: "", text: "—" }, ...rows.map((s) => ({ value: s.id, text: `${s.name} (${s.id})` }))]);
  if (selectId) $("stored").value = selectId;
}

$("upload").addEventListener("change", async (ev) => {
  const file = ev.target.files[0];
  if (!file) return;
  const text = await file.text();
  const format = /\.json$/i.test(file.name) ? "json" : "yaml";
  await command("create-msg", "POST", "/scenarios", { content: text, format, name: file.name }, async (out) => {
    await loadStored(out.id);
    say("create-msg", `stored ${out.name}`);
  });
});

$("create").addEventListener("click", async () => {
  const body = { seed: Number($("seed").value) || 0, speed: sendSpeed($("speed").value) };
  if ($("stored").value) body.scenario_id = $("stored").value; else body.preset = $("preset").value;
  await command("create-msg", "POST", "/runs", body, async (run) => { await refreshRuns(); select(run.id); });
});

let runsBusy = false;
async function refreshRuns() {
  if (runsBusy || !app.link.online) return;
  runsBusy = true;
  let runs;
  try { runs = await api("GET", "/runs"); } catch (e) { return; } finally { runsBusy = false; }
  app.link.up();
  if (!app.link.ws) app.link.attempt = 0;  // (with a stream, its frames say it holds)
  showRuns($("runs"), runs, app.run, select);
  const mine = runs.find((r) => r.id === app.run);
  if (mine && !app.link.live) showStatus(mine.status);  // no stream: the list says
  const h = app.history;  // a reset the frames did not show (the list's epoch moved on)
  if (mine && h.run === mine.id && !h.loading && h.epoch != null && mine.epoch !== h.epoch) h.load();
  if (!app.run && runs.length) select(runs[runs.length - 1].id);
}

// --- the selected run -----------------------------------------------------------------------
function select(id, again = false) {
  if (id === app.run && app.link.live && !again) return;
  if (id !== app.run) {
    app.state = null; app.cells = null; app.cellsFor = null; app.drag = null;
    app.layers.reset();
  }
  app.run = id;
  app.history.close();  // (a load still on its way for the run before goes nowhere)
  app.history = new History(id, drawCharts);
  if (app.parent) app.parent.close();
  app.parent = null;
  setText($("run-parent"), "");
  app.replay.select(id);
  setText($("run-title"), id);
  $("exp-metrics").href = `${API}/runs/${id}/metrics?format=csv`;
  $("exp-traj").href = `${API}/runs/${id}/trajectory?format=csv`;
  $("exp-events").href = `${API}/runs/${id}/events`;
  markSelected($("runs"), id);
  api("GET", `/runs/${id}`).then((r) => {
    if (app.run !== id) return;
    if (!app.state) showStatus(r.status);
    app.replay.info(r);
    if (r.parent) {  // a fork: its parent's curves under its own, from the fork's step
      setText($("run-parent"), `forked from ${r.parent.slice(0, 6)} at step ${r.parent_step}`);
      app.parent = new History(r.parent, drawCharts, r.parent_epoch);
    }
  }).catch(() => {});
  app.link.open(id);
  api("GET", `/runs/${id}/state`).then((s) => onState(s, true)).catch(() => {});
  app.view.want({ run_id: id });  // the 3D view follows (live: a replay asks for its frames)
}

// the server answers again: everything the console shows comes back from it
async function resync(id) {
  app.cellsFor = app.cellsFor && { ...app.cellsFor, key: null };  // fetch the cells again
  await loadView().catch((e) => say("view-msg", e.message));
  await refreshRuns();
  if (id) select(id, true);
}

function showStatus(status) {
  setText($("run-status"), status);
  setClass($("run-status"), `badge ${status}`);
}

function showState(s) {
  showStatus(s.status);
  setText($("t-now"), `t = ${s.t.toFixed(2)} s, H = ${s.H == null ? "—" : s.H.toPrecision(5)}`);
  if (document.activeElement !== $("kind")) $("kind").value = s.partition.kind;
  if (s.controller && document.activeElement !== $("law")) $("law").value = s.controller.law;
  showValue($("run-speed"), shown(s.speed));
  // a run that cannot keep its pace says so rather than starving the operator's commands
  setText($("pace"), s.status === "running" && s.achieved_speed != null && s.speed !== "max"
    ? `${s.achieved_speed.toFixed(2)}x achieved${s.lag_s > 0.5 ? `, ${s.lag_s.toFixed(1)} s behind` : ""}`
    : (s.stepping ? `${s.stepping} steps to go` : ""));
}

// a state of the selected run: a frame of its stream, or (`rest`) the answer of GET /state
function onState(s, rest = false) {
  if (!s || s.run_id !== app.run) return;
  app.state = s;
  app.history.frame(s, rest);
  app.replay.track(s);
  if (app.replay.active) { showStatus(s.status); return; }  // (a replayed frame is shown)
  showState(s);
  draw();
  showAgents($("agents"), s.agents, editAgent);
  wantCells();
  app.layers.update(s);  // trails; the density and maps when their version changed
}

// a replayed frame of the selected run (GET /frame): drawn in the newest state's place
function showFrame(f) {
  app.drag = null;
  setText($("t-now"), `replay t = ${f.t.toFixed(2)} s, H = ${f.H == null ? "—" : f.H.toPrecision(5)}`);
  app.layers.showFrame(f);
  draw();
  showAgents($("agents"), f.agents, editAgent);
  drawCharts();
}

// back from a replay to the newest state
function showNewest() {
  const s = app.state;
  if (!s) return;
  showState(s);
  app.layers.leaveFrame(s);
  draw();
  showAgents($("agents"), s.agents, editAgent);
  drawCharts();
  wantCells();
}

// what the field shows: the replayed frame, else the newest state and its cells
const onField = () => (app.replay.active && app.replay.frame
  ? { state: app.replay.frame, cells: app.replay.frame.cells } : { state: app.state, cells: app.cells });

function draw() {
  const { state, cells } = onField();
  drawField($("field"), state, cells, app.drag, app.layers);
}

// the charts are drawn at most once a frame, however many states and pages come
let chartsDue = false;
function drawCharts() {
  if (chartsDue) return;
  chartsDue = true;
  requestAnimationFrame(() => {
    chartsDue = false;
    const f = app.replay.active && app.replay.frame;
    app.history.draw($("chart-h"), $("chart-d"), {
      cursor: f ? f.t : null, parent: app.parent, parentLabel: "parent (dashed)" });
  });
}

// The cells change only with a new published state: they are fetched when the state's
// (run, revision) is new, one request at a time and at most every CELLS_MS while a running
// run keeps changing (the newest revision wins).
const CELLS_MS = 200;
const cellsKey = (s) => `${s.run_id}@${s.revision}`;
let cellsLast = -Infinity, cellsTimer = null;
async function wantCells() {
  const s = app.state;
  if (!s || app.cellsBusy || cellsTimer || !app.link.online) return;
  const key = cellsKey(s);
  if (app.cellsFor && app.cellsFor.key === key) return;
  const wait = cellsLast + CELLS_MS - performance.now();
  if (wait > 0) { cellsTimer = setTimeout(() => { cellsTimer = null; wantCells(); }, wait); return; }
  cellsLast = performance.now();
  app.cellsBusy = true;
  try {
    const c = await api("GET", `/runs/${s.run_id}/cells?max_pixels=140`);
    if (app.run === s.run_id) { app.cells = c; app.cellsFor = { key, run: s.run_id, step: s.step }; }
  } catch (e) {
    if (e.status === undefined) return;  // no answer: the reconnect fetches them again
    // a stored-only run has no cells to give: the ones drawn stay if they are of this state
    const had = app.cellsFor;
    if (!(e.status === 409 && had && had.run === s.run_id && had.step === s.step)) app.cells = null;
    app.cellsFor = { key, run: s.run_id, step: had && had.run === s.run_id ? had.step : null };
  } finally {
    app.cellsBusy = false;
  }
  draw();
  wantCells();  // a newer state came meanwhile
}

// the exports are plain links; with a token they are fetched with it and saved from memory
for (const a of [$("exp-metrics"), $("exp-traj"), $("exp-events")]) {
  a.addEventListener("click", async (ev) => {
    const t = token();
    if (!t || !app.run) return;
    ev.preventDefault();
    try {
      const r = await fetch(a.href, { headers: { authorization: `Bearer ${t}` } });
      if (!r.ok) throw new Error(`${r.status} ${r.statusText}`);
      const name = (/filename="([^"]+)"/.exec(r.headers.get("content-disposition") || "") || [])[1];
      const url = URL.createObjectURL(await r.blob());
      el("a", { href: url, download: name || `${app.run}-${a.textContent}.json` }).click();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (e) { say("run-msg", `export: ${e.message}`); }
  });
}

// --- the run's commands and edits ----------------------------------------------------------
const runCommand = (method, path, body, after) =>
  (app.run ? command("run-msg", method, `/runs/${app.run}${path}`, body, after) : Promise.resolve());

for (const b of document.querySelectorAll("button[data-cmd]")) {
  b.addEventListener("click", () => runCommand("POST", `/${b.dataset.cmd}`, undefined, refreshRuns));
}
$("step").addEventListener("click", () => runCommand("POST", "/step", { steps: 1 }));
$("run-speed").addEventListener("change", () => runCommand("PUT", "/speed", { speed: sendSpeed($("run-speed").value) }));
$("kind").addEventListener("change", () => runCommand("PUT", "/partition", { kind: $("kind").value }));
$("law").addEventListener("change", () => runCommand("PUT", "/controller", { law: $("law").value }));

function editAgent(id, what, c) {
  if (what === "health") return runCommand("PATCH", `/agents/${id}`, { health: Number(c.value) });
  if (what === "faulty") return runCommand("PATCH", `/agents/${id}`, { faulty: c.checked, delay: c.checked ? 0.5 : 0 });
  return runCommand("POST", `/agents/${id}/${what}`);
}

dragPeaks($("field"), {
  get: () => ({ state: app.replay.active ? null : app.state, drag: app.drag }),  // (not a frame's)
  setDrag: (d) => { app.drag = d; },
  redraw: draw,
  drop: (peaks) => runCommand("PUT", "/density", { peaks }),
});

// --- the 3D view ----------------------------------------------------------------------------
async function loadView() {
  const cfg = await api("GET", "/config");
  if (cfg.auth && mayAsk()) askToken("");  // changes need the token
  if (!cfg.viser_url) {
    app.viewOn = false;
    $("view3d").hidden = true;
    $("view-open").hidden = true;
    say("view-msg", "the 3D view is off (the server runs with --no-viser)");
    return;
  }
  app.viewOn = true;
  const view = await api("GET", "/view");
  if (view.read_only) say("view-msg", "the 3D view is read-only (a token guards the edits, or the server listens beyond loopback): edit here");
  $("view3d").hidden = false;
  $("view-open").hidden = false;
  $("view3d").src = cfg.viser_url + "/";  // (set again after a reconnect: the view reloads)
  $("view-open").href = cfg.viser_url + "/";
  if (app.run) {
    const f = app.replay.active && app.replay.frame;  // (a replayed frame: the view shows it too)
    app.view.want(f ? { run_id: app.run, step: f.step, epoch: f.epoch } : { run_id: app.run });
  }
}

// --- start ----------------------------------------------------------------------------------
app.layers = new FieldLayers($("layers"), { redraw: () => draw(), online: () => !!(app.link && app.link.online) });
app.view = new ViewFollower(() => app.viewOn);  // what the 3D view shows (PUT /view)
app.replay = new Replay({
  show: showFrame,
  back: showNewest,
  forked: async (run) => { await refreshRuns(); select(run.id); },
  ask: () => app.layers.ask(app.state),
  view: app.view,
});
app.link = new Link($("conn"), {
  onState,
  resync,
  onAuth: () => { if (mayAsk()) askToken(""); },
});
hooks.unreachable = () => app.link.lost();
hooks.signedIn = () => { if (app.run && !app.link.ws) app.link.open(app.run); };
const every = Number(new URLSearchParams(location.search).get("refresh"));
if (every >= 50) REFRESH_MS.runs = every;

wireSweeps();
loadVocabulary().catch((e) => say("run-msg", e.message));
loadView().catch((e) => say("view-msg", e.message));
loadPresets().catch((e) => say("create-msg", e.message));
loadStored().catch(() => {});
refreshRuns();
setInterval(refreshRuns, REFRESH_MS.runs);
