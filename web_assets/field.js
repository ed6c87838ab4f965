// The 2D field: the priority density and a mission's probability maps (heat maps), the
// cells (exact outlines, raster labels or polygons), the field and its obstacles, a
// mission's targets and search vehicles, the priority peaks (draggable) and the agents with
// their centroids and uncertainty discs; each layer but the field's outline, the peaks and
// the agents can be hidden (layers.js).
import { drawSearchAbove, drawSearchBelow, drawUnder } from "./layers.js";

export const COLORS = ["#2563eb", "#dc2626", "#16a34a", "#9333ea", "#ea580c", "#0891b2", "#ca8a04",
  "#db2777", "#4b5563", "#65a30d", "#7c3aed", "#0d9488"];

// canvas pixels <-> world metres for `state`'s field on `canvas`
export function frame(canvas, state) {
  const poly = state.field.polygon;
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const [x, y] of poly) { x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y); }
  const c = canvas;
  const pad = 16, s = Math.min((c.width - 2 * pad) / (x1 - x0), (c.height - 2 * pad) / (y1 - y0));
  return {
    s, x0, y0,
    px: (x, y) => [pad + (x - x0) * s, c.height - pad - (y - y0) * s],
    world: (u, v) => [x0 + (u - pad) / s, y0 + (c.height - pad - v) / s],
  };
}

// draw `state` with its `cells` (null: none yet); `drag`: the peak being dragged {index, mean};
// `layers`: a layers.js FieldLayers (which layers are shown, the density, maps and trails;
// none: the cells, obstacles, centroids and discs only)
export function drawField(canvas, state, cells, drag, layers) {
  const c = canvas, g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!state) return;
  const f = frame(c, state);
  const on = (id) => !layers || layers.on(id);
  const index = Object.fromEntries(state.agents.map((a, i) => [a.id, i]));
  drawUnder(g, f, state, layers);
  if (!on("cells")) cells = null;
  if (cells && cells.boundaries) {       // exact outlines: each region's rings, even-odd
    const regions = new Map();             // agent id (null: neutral) -> its rings
    for (const r of cells.boundaries) {
      if (!regions.has(r.agent)) regions.set(r.agent, []);
      regions.get(r.agent).push(r.points);
    }
    for (const [agent, rings] of regions) {
      g.beginPath();
      for (const pts of rings) {
        pts.forEach(([x, y], j) => { const [u, v] = f.px(x, y); j ? g.lineTo(u, v) : g.moveTo(u, v); });
        g.closePath();
      }
      g.fillStyle = agent === null ? "#d1d5db" : COLORS[index[agent] % COLORS.length] + "33";
      g.fill("evenodd");
      g.strokeStyle = "#64748b"; g.lineWidth = 0.8; g.stroke();
    }
  } else if (cells && cells.labels) {    // raster cells: a coloured pixel per label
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
  if (on("obstacles")) for (const ob of state.field.obstacles) outline(ob, "#4b5563");
  drawSearchBelow(g, f, state, layers);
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
    if (on("centroids")) {
      g.strokeStyle = col; g.setLineDash([3, 3]); g.beginPath(); g.moveTo(u, v); g.lineTo(cu, cv); g.stroke();
      g.setLineDash([]);
    }
    if (a.uncertainty > 0 && on("discs")) {
      g.beginPath(); g.arc(u, v, a.uncertainty * f.s, 0, 2 * Math.PI);
      g.strokeStyle = "#dc262688"; g.stroke();
    }
    g.fillStyle = a.mode === "hold" ? "#9ca3af" : col;
    g.beginPath(); g.arc(u, v, 5, 0, 2 * Math.PI); g.fill();
    g.fillStyle = "#111827"; g.fillText(a.id, u + 6, v - 6);
    if (on("centroids")) { g.strokeStyle = "#111827"; g.lineWidth = 1.5; g.strokeRect(cu - 2, cv - 2, 4, 4); }
  });
  drawSearchAbove(g, f, state, layers);
}

// Dragging a peak on `canvas`: `get()` gives {state, drag}, `setDrag(d)` keeps the drag,
// `redraw()` draws, `drop(peaks)` sends the density with the moved peak.
export function dragPeaks(canvas, { get, setDrag, redraw, drop }) {
  const at = (ev) => {
    const r = canvas.getBoundingClientRect();
    return [(ev.clientX - r.left) * canvas.width / r.width, (ev.clientY - r.top) * canvas.height / r.height];
  };
  canvas.addEventListener("mousedown", (ev) => {
    const { state } = get();
    if (!state || !state.peaks.length) return;
    const f = frame(canvas, state), [u, v] = at(ev);
    state.peaks.forEach((pk, k) => {
      const [pu, pv] = f.px(pk.mean[0], pk.mean[1]);
      if (Math.hypot(pu - u, pv - v) < 14) setDrag({ index: k, mean: pk.mean.slice() });
    });
  });
  canvas.addEventListener("mousemove", (ev) => {
    const { state, drag } = get();
    if (!drag || !state) return;
    drag.mean = frame(canvas, state).world(...at(ev));
    redraw();
  });
  window.addEventListener("mouseup", () => {
    const { state, drag } = get();
    if (!drag) return;
    setDrag(null);
    if (!state) return;
    drop(state.peaks.map((pk, k) => ({ ...pk, mean: k === drag.index ? drag.mean : pk.mean })));
  });
}
