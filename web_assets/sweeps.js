// The sweep panel: start a sweep over seeds (and a grid), follow its progress, list its grid
// points (rows kept by point) and chart the selected point's mean H.
import { api, command } from "./api.js";
import { chart } from "./charts.js";
import { $, el, say, setClass, setText, syncRows } from "./dom.js";

// "PATH=V1,V2,..." a line -> {path: [values]}: JSON values (a list keeps its commas), else
// comma-separated, each JSON or a bare string (as covcon sweep --grid)
export function parseGrid(text) {
  const grid = {};
  for (const line of text.split("\n").map((l) => l.trim()).filter(Boolean)) {
    const at = line.indexOf("=");
    if (at < 1) throw new Error(`grid line "${line}": expected PATH=V1,V2,...`);
    const raw = line.slice(at + 1);
    let values;
    try { values = JSON.parse(`[${raw}]`); } catch (e) {
      values = raw.split(",").map((v) => { try { return JSON.parse(v); } catch (e2) { return v.trim(); } });
    }
    grid[line.slice(0, at).trim()] = values;
  }
  return grid;
}

const sweep = { id: null, point: 0, last: null };  // the sweep shown, its chosen point

function showPoints(sw) {
  $("sweep-points").hidden = sw.points.length < 2;
  syncRows($("sweep-points").tBodies[0], sw.points, (p) => String(p.point),
    (id) => {
      const tr = el("tr", {}, el("td"), el("td"), el("td"));
      tr.addEventListener("click", () => {
        sweep.point = Number(id);
        if (sweep.last) { showPoints(sweep.last); showChart(sweep.last); }
      });
      return tr;
    },
    (tr, p) => {
      const h = p.metrics.H_final || {};
      const text = h.mean == null ? "—" : `${h.mean.toPrecision(4)} +- ${(h.std || 0).toPrecision(2)}`;
      const vals = Object.entries(p.values).map(([k, v]) => `${k}=${JSON.stringify(v)}`).join(", ");
      setText(tr.cells[0], vals);
      setText(tr.cells[1], `${p.runs}${p.failed ? ` (+${p.failed} failed)` : ""}`);
      setText(tr.cells[2], text);
      setClass(tr, p.point === sweep.point ? "sel" : "");
    });
}

function showChart(sw) {
  const p = sw.points.find((q) => q.point === sweep.point);
  const m = sw.points.length > 1 ? p && p.mean : sw.mean;
  const what = sw.points.length > 1 ? `point ${sweep.point}: mean H over ${p ? p.runs : 0} runs` : `mean H over ${sw.done} runs`;
  if (m) chart($("sweep-chart"), m.t, m.mean_H, what, "#16a34a", m.std_H);
}

async function poll(id) {
  let sw;
  try { sw = await api("GET", `/sweeps/${id}`); } catch (e) {
    if (id === sweep.id) { say("sweep-msg", e.message); setTimeout(() => poll(id), 2000); }
    return;
  }
  if (id !== sweep.id) return;  // a newer sweep took the panel
  sweep.last = sw;
  const open = sw.status === "running" || sw.status === "queued";
  $("sweep-progress").value = sw.progress;
  $("sweep-cancel").hidden = !open;
  setText($("sweep-status"), `${sw.status}: ${sw.done} / ${sw.total} runs` + (sw.failed ? `, ${sw.failed} failed` : "")
    + (sw.points.length > 1 ? ` over ${sw.points.length} grid points` : ""));
  showPoints(sw);
  showChart(sw);
  if (open) setTimeout(() => poll(id), 500);
  else say("sweep-msg", sw.status === "finished" ? "" : `${sw.status}: ${sw.error || ""}`);
}

export function wireSweeps() {
  $("sweep-start").addEventListener("click", async () => {
    const body = { preset: $("sweep-preset").value, count: Number($("sweep-count").value) || 1 };
    const tf = Number($("sweep-tfinal").value);
    if (tf > 0) body.t_final = tf;
    let grid;
    try { grid = parseGrid($("sweep-grid").value); } catch (e) { say("sweep-msg", e.message); return; }
    if (Object.keys(grid).length) body.grid = grid;
    await command("sweep-msg", "POST", "/sweeps", body, (sw) => {
      sweep.id = sw.id; sweep.point = 0; sweep.last = null;
      $("sweep-points").tBodies[0].replaceChildren();  // a new sweep's points
      poll(sw.id);
    });
  });
  $("sweep-cancel").addEventListener("click", () => {
    if (sweep.id) command("sweep-msg", "POST", `/sweeps/${sweep.id}/cancel`);
  });
}
