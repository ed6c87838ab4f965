// The 2D field's layers: which are shown (the checkboxes beside the field), the data only
// some of them need (the priority density and a mission's probability maps, fetched by
// REST when their version changes and only while their layer is on; the search vehicles'
// trails, kept here from successive states), their legends and how each is drawn.
import { api } from "./api.js";

// layer id -> what it draws (the checkboxes in index.html carry data-layer="<id>")
export const LAYERS = {
  density: "the priority density phi as a heat map",
  maps: "a mission's probability maps (sum over the targets of P(target in cell))",
  search: "search vehicles, their trails, look-ahead paths and footprints",
  targets: "targets' a-priori regions, their positions and detections",
  obstacles: "obstacles",
  cells: "the agents' cells",
  centroids: "agents' centroids",
  discs: "uncertainty discs",
};

// search vehicles u1, u2, ...: colours none of the agents, the ramps or the cells use
export const SEARCH_COLORS = ["#00b8d9", "#e600e6", "#66cc00", "#ff8c00", "#6d28d9", "#8b5a2b"];
export const TRAIL_POINTS = 2000;  // per vehicle, the newest kept
const FETCH_MS = 250;              // at most one fetch of a kind this often (newest wins)

// colour ramps: stops [t, r, g, b, a] for t in [0, 1]
export const HEAT = [[0, 255, 255, 204, 0], [0.15, 255, 237, 160, 120], [0.35, 254, 178, 76, 170],
  [0.6, 240, 59, 32, 200], [0.85, 189, 0, 38, 225], [1, 90, 0, 20, 245]];
export const MAPS = [[0, 247, 251, 255, 0], [0.05, 198, 219, 239, 90], [0.4, 107, 174, 214, 140],
  [0.75, 33, 113, 181, 180], [1, 8, 48, 107, 215]];

export function ramp(stops, t) {
  t = Math.min(1, Math.max(0, t));
  let k = 1;
  while (k < stops.length - 1 && stops[k][0] < t) k++;
  const [t0, ...a] = stops[k - 1], [t1, ...b] = stops[k];
  const u = t1 > t0 ? (t - t0) / (t1 - t0) : 0;
  return a.map((v, i) => Math.round(v + (b[i] - v) * u));
}

// a grid {extent, shape: [ny, nx], values (row 0 at y0; null: no value)} as an image of
// nx x ny pixels coloured by `stops` from 0 to `top`, or with `decades` on a log scale from
// top / 10^decades to top (made once per grid)
export const MAP_DECADES = 4;
const images = new WeakMap();
function image(grid, stops, top, decades) {
  let img = images.get(grid);
  if (img) return img;
  const [ny, nx] = grid.shape;
  img = document.createElement("canvas");
  img.width = nx; img.height = ny;
  const g = img.getContext("2d"), data = g.createImageData(nx, ny);
  for (let iy = 0; iy < ny; iy++) {
    const row = grid.values[iy], out = (ny - 1 - iy) * nx;  // row 0 (y0) at the bottom
    for (let ix = 0; ix < nx; ix++) {
      const v = row[ix];
      if (v === null || !(top > 0) || (decades && !(v > 0))) continue;
      const [r, gg, b, a] = ramp(stops, decades ? 1 + Math.log10(v / top) / decades : v / top);
      data.data.set([r, gg, b, a], 4 * (out + ix));
    }
  }
  g.putImageData(data, 0, 0);
  images.set(grid, img);
  return img;
}

// draw `grid` into the world rectangle of its extent on `g` (frame `f`), clipped to `clip`
export function drawGrid(g, f, grid, stops, top, clip, decades = 0) {
  const [x0, y0, x1, y1] = grid.extent;
  const [u0, v1] = f.px(x0, y0), [u1, v0] = f.px(x1, y1);
  g.save();
  if (clip) { g.beginPath(); polyPath(g, f, clip); g.clip(); }
  g.imageSmoothingEnabled = true;
  g.drawImage(image(grid, stops, top, decades), u0, v0, u1 - u0, v1 - v0);
  g.restore();
}

export function polyPath(g, f, pts) {
  pts.forEach(([x, y], j) => { const [u, v] = f.px(x, y); j ? g.lineTo(u, v) : g.moveTo(u, v); });
  g.closePath();
}

// the cells of a map grid ({extent, shape}) swept by the segment a -> b (sim.footprint_cells:
// four samples a cell, the start excluded); [ix, iy] pairs
export function sweptCells(grid, a, b) {
  const [x0, y0, x1, y1] = grid.extent, [ny, nx] = grid.shape;
  const dx = (x1 - x0) / nx, dy = (y1 - y0) / ny;
  const n = Math.max(1, Math.ceil(Math.hypot(b[0] - a[0], b[1] - a[1]) / (Math.min(dx, dy) / 4)));
  const seen = new Set(), out = [];
  for (let k = 1; k <= n; k++) {
    const x = a[0] + (b[0] - a[0]) * k / n, y = a[1] + (b[1] - a[1]) * k / n;
    const ix = Math.min(nx - 1, Math.floor((x - x0) / dx)), iy = Math.min(ny - 1, Math.floor((y - y0) / dy));
    if (ix < 0 || iy < 0 || seen.has(iy * nx + ix)) continue;
    seen.add(iy * nx + ix); out.push([ix, iy]);
  }
  return out;
}

// One kind of fetched data: fetched for a key (run and version), one request at a time and
// at most every FETCH_MS; the newest key wins.
class Fetched {
  constructor(path, done) { this.path = path; this.done = done; this.reset(); }
  reset() { this.data = null; this.key = null; this.busy = false; this.last = -Infinity; }
  want(key, run, online) {
    if (this.busy || this.timer || key === this.key || !online()) return;
    const wait = this.last + FETCH_MS - performance.now();
    if (wait > 0) { this.timer = setTimeout(() => { this.timer = null; this.again(); }, wait); return; }
    this.last = performance.now();
    this.busy = true;
    api("GET", this.path(run)).then((d) => { this.data = d; this.key = key; })
      .catch((e) => { if (e.status !== undefined) { this.data = null; this.key = key; } })
      .finally(() => { this.busy = false; this.done(); this.again(); });
  }
}

export class FieldLayers {
  // `box`: the element holding the checkboxes and legends; `redraw()`: draw the field;
  // `online()`: the server answers (no fetch while it does not)
  constructor(box, { redraw, online }) {
    this.box = box;
    this.redraw = redraw;
    this.online = online;
    this.state = null;
    this.shown = {};
    for (const c of box.querySelectorAll("input[data-layer]")) {
      this.shown[c.dataset.layer] = c.checked;
      c.title = LAYERS[c.dataset.layer] || "";
      c.addEventListener("change", () => {
        this.shown[c.dataset.layer] = c.checked;
        this.update(this.state);
        this.redraw();
      });
    }
    const drawn = () => { this.legend(); this.redraw(); };
    this.density = new Fetched((run) => `/runs/${run}/density?pixels=160`, drawn);
    this.maps = new Fetched((run) => `/runs/${run}/maps`, drawn);
    this.density.again = () => this.update(this.state);  // a newer version came meanwhile
    this.maps.again = () => this.update(this.state);
    this.trails = new Map();  // search vehicle id -> [[x, y], ...]
    this.trailOf = null;      // {run, step} the trails are of
    for (const [id, stops] of [["density", HEAT], ["maps", MAPS]]) {
      const c = box.querySelector(`canvas[data-ramp="${id}"]`);
      if (!c) continue;
      const g = c.getContext("2d");
      for (let u = 0; u < c.width; u++) {
        const [r, gg, b, a] = ramp(stops, u / (c.width - 1));
        g.fillStyle = `rgba(${r},${gg},${b},${a / 255})`; g.fillRect(u, 0, 1, c.height);
      }
    }
  }

  on(id) { return this.shown[id] !== false; }

  // a new run is selected: nothing of the old one stays
  reset() {
    this.density.reset(); this.maps.reset();
    this.trails = new Map(); this.trailOf = null; this.state = null;
    this.legend();
  }

  // a new state: trails grow, and what changed is fetched (only for the layers shown)
  update(s) {
    if (!s) return;
    this.state = s;
    this.track(s);
    if (s.kept_every !== undefined) { this.legend(); return; }  // a frame brings its own
    const online = this.online;
    if (this.on("density")) this.density.want(`${s.run_id}@${s.density_version}`, s.run_id, online);
    if (s.search && this.on("maps")) this.maps.want(`${s.run_id}@${s.search.version}`, s.run_id, online);
    this.legend();
  }

  // a replayed frame (GET /frame, asked with `ask()`): its density and maps come with it
  showFrame(f) {
    this.state = f;
    this.track(f);
    for (const kind of ["density", "maps"]) {
      if (f[kind] === undefined) continue;  // (not asked: its layer is off)
      this[kind].data = f[kind] && { ...f[kind], run_id: f.run_id };
      this[kind].key = `${f.run_id}@frame`;
    }
    this.legend();
  }

  // what a frame should bring: the grids of the layers shown
  ask(s) {
    return (this.on("density") ? "&density=true" : "") + (s && s.search && this.on("maps") ? "&maps=true" : "");
  }

  // back from a replay: the newest state's density and maps are fetched again
  leaveFrame(s) {
    this.density.reset(); this.maps.reset();
    this.trails = new Map(); this.trailOf = null;
    this.update(s);
  }

  track(s) {
    const had = this.trailOf;
    if (!had || had.run !== s.run_id || s.step < had.step) this.trails = new Map();  // new run, reset
    this.trailOf = { run: s.run_id, step: s.step };
    if (!s.search) return;
    for (const v of s.search.vehicles) {
      let t = this.trails.get(v.id);
      if (!t) this.trails.set(v.id, t = []);
      const last = t[t.length - 1];
      if (!last || last[0] !== v.p[0] || last[1] !== v.p[1]) t.push([v.p[0], v.p[1]]);
      if (t.length > TRAIL_POINTS) t.splice(0, t.length - TRAIL_POINTS);
    }
  }

  // the data drawn now, when it is of the run drawn
  current(kind) {
    const f = this[kind], s = this.state;
    return f.data && s && f.data.run_id === s.run_id && this.on(kind) ? f.data : null;
  }

  legend() {
    const s = this.state, box = this.box;
    const put = (id, text) => { const e = box.querySelector(`[data-legend="${id}"]`); if (e) e.textContent = text; };
    const d = this.density.data && s && this.density.data.run_id === s.run_id ? this.density.data : null;
    put("density", !d ? "" : uniform(d) ? `uniform, ${d.max.toPrecision(3)}`
      : `0 … ${d.max.toPrecision(3)}${d.kind === "GridDensity" ? " (from the maps)" : ""}`);
    const m = this.maps.data && s && this.maps.data.run_id === s.run_id ? this.maps.data : null;
    put("maps", m ? `log: ${(maxOf(m) / 10 ** MAP_DECADES).toPrecision(2)} … ${maxOf(m).toPrecision(3)} P per cell, version ${m.version}`
      : (s && !s.search ? "missions only" : ""));
    const sv = box.querySelector("[data-legend='search']");
    if (sv) {
      const ids = s && s.search ? s.search.vehicles.map((v) => v.id) : [];
      const key = ids.join(",");
      if (sv.dataset.ids !== key) {
        sv.dataset.ids = key;
        sv.replaceChildren(...ids.map((id, k) => {
          const e = document.createElement("span");
          e.className = `swatch sv${k % SEARCH_COLORS.length}`;
          e.textContent = id;
          return e;
        }));
        if (!ids.length) sv.textContent = "missions only";
      }
    }
    if (s && s.search) {
      const found = s.search.detected.filter(Boolean).length;
      put("targets", `${found} of ${s.search.targets.length} detected`);
    } else put("targets", s ? "missions only" : "");
  }
}

const flat = new WeakMap();
export function uniform(grid) {
  if (!flat.has(grid)) {
    let lo = Infinity;
    for (const row of grid.values) for (const v of row) if (v !== null && v < lo) lo = v;
    flat.set(grid, grid.max > 0 && lo >= grid.max * (1 - 1e-9));
  }
  return flat.get(grid);
}

const tops = new WeakMap();
export function maxOf(grid) {
  if (!tops.has(grid)) {
    let m = 0;
    for (const row of grid.values) for (const v of row) if (v !== null && v > m) m = v;
    tops.set(grid, m);
  }
  return tops.get(grid);
}

// --- drawing (called by field.js) ----------------------------------------------------------
// what lies under the cells: the density and the maps
export function drawUnder(g, f, state, layers) {
  if (!layers) return;
  const d = layers.current("density");
  // a uniform priority is one light shade, not the ramp's darkest everywhere
  if (d) drawGrid(g, f, d, HEAT, uniform(d) ? d.max / 0.3 : d.max, state.field.polygon);
  const m = state.search ? layers.current("maps") : null;
  if (m) drawGrid(g, f, m, MAPS, maxOf(m), state.field.polygon, MAP_DECADES);
}

// regions, footprints, trails and plans: over the cells, under the agents
export function drawSearchBelow(g, f, state, layers) {
  const s = state.search;
  if (!s || !layers) return;
  if (layers.on("targets")) {
    g.save(); g.setLineDash([6, 4]); g.lineWidth = 1.5; g.strokeStyle = "#b91c1c";
    for (const [x0, y0, x1, y1] of s.regions) {
      const [u0, v0] = f.px(x0, y1), [u1, v1] = f.px(x1, y0);
      g.fillStyle = "#b91c1c14"; g.fillRect(u0, v0, u1 - u0, v1 - v0);
      g.strokeRect(u0, v0, u1 - u0, v1 - v0);
    }
    g.restore();
  }
  if (!layers.on("search")) return;
  const grid = layers.maps.data && layers.maps.data.run_id === state.run_id ? layers.maps.data : null;
  s.vehicles.forEach((v, k) => {
    const col = SEARCH_COLORS[k % SEARCH_COLORS.length];
    const t = layers.trails.get(v.id) || [];
    if (grid && t.length >= 2) {  // footprint: the map cells swept by the last move
      const [x0, y0, x1, y1] = grid.extent, [ny, nx] = grid.shape;
      const dx = (x1 - x0) / nx, dy = (y1 - y0) / ny;
      g.fillStyle = col + "66";
      for (const [ix, iy] of sweptCells(grid, t[t.length - 2], t[t.length - 1])) {
        const [u, w] = f.px(x0 + ix * dx, y0 + (iy + 1) * dy);
        g.fillRect(u, w, dx * f.s + 0.5, dy * f.s + 0.5);
      }
    }
    if (t.length >= 2) {  // trail
      g.beginPath();
      t.forEach(([x, y], j) => { const [u, w] = f.px(x, y); j ? g.lineTo(u, w) : g.moveTo(u, w); });
      g.strokeStyle = col; g.lineWidth = 2; g.lineJoin = "round"; g.stroke();
    }
    if (v.plan.length >= 2) {  // look-ahead path [6.2]
      g.save(); g.setLineDash([3, 3]); g.lineWidth = 1.2; g.strokeStyle = col;
      g.beginPath();
      v.plan.forEach(([x, y], j) => { const [u, w] = f.px(x, y); j ? g.lineTo(u, w) : g.moveTo(u, w); });
      g.stroke(); g.restore();
    }
  });
}

// the vehicles and the targets: on top of everything
export function drawSearchAbove(g, f, state, layers) {
  const s = state.search;
  if (!s || !layers) return;
  if (layers.on("targets")) {
    s.targets.forEach(([x, y], k) => {
      const [u, v] = f.px(x, y), found = s.detected[k];
      g.lineWidth = 2;
      if (found) {
        g.fillStyle = "#16a34a"; g.beginPath(); g.arc(u, v, 6, 0, 2 * Math.PI); g.fill();
        g.strokeStyle = "#14532d"; g.beginPath(); g.arc(u, v, 10, 0, 2 * Math.PI); g.stroke();
      } else {
        g.strokeStyle = "#b91c1c";
        g.beginPath(); g.moveTo(u - 5, v - 5); g.lineTo(u + 5, v + 5); g.moveTo(u + 5, v - 5); g.lineTo(u - 5, v + 5); g.stroke();
      }
    });
  }
  if (!layers.on("search")) return;
  s.vehicles.forEach((veh, k) => {
    const [u, v] = f.px(veh.p[0], veh.p[1]), a = -veh.yaw;  // canvas y points down
    g.save(); g.translate(u, v); g.rotate(a);
    g.beginPath(); g.moveTo(9, 0); g.lineTo(-6, 6); g.lineTo(-3, 0); g.lineTo(-6, -6); g.closePath();
    g.fillStyle = SEARCH_COLORS[k % SEARCH_COLORS.length]; g.fill();
    g.strokeStyle = "#111827"; g.lineWidth = 1; g.stroke();
    g.restore();
    g.fillStyle = "#111827"; g.fillText(veh.id, u + 8, v + 12);
  });
}
