// The metric charts: a line (with an optional +- band) over time, and the selected run's
// history of H and the minimum distance: its stored metrics, then the frames it streams.
import { api } from "./api.js";

// A long line is drawn decimated to the canvas's columns: in each pixel column its first,
// lowest, highest and last points (in time order), so a 100,000-step run draws as fast as a
// short one and looks the same.
function decimate(pts, x0, dx, columns) {
  if (pts.length <= 4 * columns) return pts;
  const out = [];
  let col = -1, first = 0, lo = 0, hi = 0, last = 0;
  const flush = () => {
    for (const i of [...new Set([first, lo, hi, last])].sort((a, b) => a - b)) out.push(pts[i]);
  };
  for (let i = 0; i < pts.length; i++) {
    const c = Math.min(columns - 1, Math.floor((pts[i][0] - x0) / (dx || 1) * columns));
    if (c !== col) {
      if (col >= 0) flush();
      col = c; first = lo = hi = last = i;
      continue;
    }
    last = i;
    if (pts[i][1] < pts[lo][1]) lo = i;
    if (pts[i][1] > pts[hi][1]) hi = i;
  }
  if (col >= 0) flush();
  return out;
}

const finitePoints = (xs, ys) => {
  const pts = [];
  for (let i = 0; i < xs.length; i++) if (ys[i] != null && isFinite(ys[i])) pts.push([xs[i], ys[i], i]);
  return pts;
};

// `opts.others`: lines drawn under it on the same axes ({xs, ys, color, label}, e.g. a
// fork's parent); `opts.cursor`: a time marked by a vertical line (a replayed frame's)
export function chart(canvas, xs, ys, label, color, band, opts = {}) {
  const g = canvas.getContext("2d"), W = canvas.width, Hh = canvas.height, pad = 28;
  g.clearRect(0, 0, W, Hh);
  g.fillStyle = "#374151"; g.fillText(label, pad, 10);
  const others = (opts.others || []).map((o) => ({ ...o, pts: finitePoints(o.xs, o.ys) }))
    .filter((o) => o.pts.length >= 2);
  let pts = finitePoints(xs, ys);
  if (pts.length < 2) return;
  let xmin = pts[0][0], xmax = pts[pts.length - 1][0], ymin = Infinity, ymax = -Infinity;
  for (const o of others) { xmin = Math.min(xmin, o.pts[0][0]); xmax = Math.max(xmax, o.pts[o.pts.length - 1][0]); }
  const columns = Math.max(1, Math.round(W - pad - 6));
  if (!band) pts = decimate(pts, xmin, xmax - xmin, columns);
  for (const o of others) o.pts = decimate(o.pts, xmin, xmax - xmin, columns);
  for (const [, y] of pts) { ymin = Math.min(ymin, y); ymax = Math.max(ymax, y); }
  for (const o of others) for (const [, y] of o.pts) { ymin = Math.min(ymin, y); ymax = Math.max(ymax, y); }
  if (band) for (const [, y, i] of pts) { ymax = Math.max(ymax, y + band[i]); ymin = Math.min(ymin, y - band[i]); }
  if (ymax === ymin) ymax = ymin + 1;
  const X = (x) => pad + (x - xmin) / (xmax - xmin || 1) * (W - pad - 6);
  const Y = (y) => Hh - 14 - (y - ymin) / (ymax - ymin) * (Hh - 30);
  g.strokeStyle = "#e5e7eb"; g.strokeRect(pad, 16, W - pad - 6, Hh - 30);
  g.fillStyle = "#6b7280";
  g.fillText(ymax.toPrecision(3), 0, 22); g.fillText(ymin.toPrecision(3), 0, Hh - 14);
  const xl = `${xmax.toFixed(1)} s`;
  g.fillText(xl, W - g.measureText(xl).width - 2, Hh - 2);  // (whole, however long the run)
  if (band) {
    g.fillStyle = color + "33"; g.beginPath();
    pts.forEach(([x, y, i], k) => { const u = X(x), v = Y(y + band[i]); k ? g.lineTo(u, v) : g.moveTo(u, v); });
    for (let k = pts.length - 1; k >= 0; k--) g.lineTo(X(pts[k][0]), Y(pts[k][1] - band[pts[k][2]]));
    g.fill();
  }
  let lx = pad + 2 + g.measureText(label).width + 12;
  for (const o of others) {
    g.strokeStyle = o.color; g.lineWidth = 1.5; g.setLineDash([4, 3]); g.beginPath();
    o.pts.forEach(([x, y], i) => { i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)); });
    g.stroke(); g.setLineDash([]);
    if (o.label) { g.fillStyle = o.color; g.fillText(o.label, lx, 10); lx += g.measureText(o.label).width + 10; }
  }
  g.strokeStyle = color; g.lineWidth = 1.5; g.beginPath();
  pts.forEach(([x, y], i) => { i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)); });
  g.stroke();
  if (opts.cursor != null && isFinite(opts.cursor)) {
    const u = Math.floor(X(Math.min(xmax, Math.max(xmin, opts.cursor)))) + 0.5;  // (crisp)
    g.strokeStyle = "#111827"; g.lineWidth = 1; g.beginPath();
    g.moveTo(u, 16); g.lineTo(u, Hh - 14); g.stroke();
  }
}

// The history's bounds: points kept per series (`cap`), metrics rows per request (`page`),
// frames kept while the stored rows load (`pending`). (History.limits: a test may lower them.)
export const LIMITS = { cap: 8192, page: 20000, pending: 2000 };

// One metric over time, bounded: its points go into buckets of `stride` points, each kept
// as its lowest and highest point; past `cap` / 2 buckets, pairs of neighbours merge and the
// stride doubles. So the whole run stays in at most `cap` points (its first and newest
// too), evenly spread over its time, with its extremes.
class Series {
  constructor() {
    this.lo = []; this.hi = [];  // per bucket: its lowest and highest point, [t, y]
    this.stride = 1;             // points per bucket
    this.cur = null;             // the bucket being filled: {lo, hi, n}
    this.first = null; this.last = null;
    this.view = null;            // {t, y} to draw, built when asked
  }

  push(t, y) {
    if (y == null || !isFinite(y)) return;
    const p = [t, y];
    this.view = null;
    if (!this.first) this.first = p;
    this.last = p;
    const c = this.cur;
    if (!c) this.cur = { lo: p, hi: p, n: 1 };
    else { c.n += 1; if (y < c.lo[1]) c.lo = p; if (y > c.hi[1]) c.hi = p; }
    if (this.cur.n < this.stride) return;
    this.lo.push(this.cur.lo); this.hi.push(this.cur.hi); this.cur = null;
    if (this.lo.length > LIMITS.cap / 2) this.compact();
  }

  compact() {
    const lo = [], hi = [], n = this.lo.length;
    for (let i = 0; i + 1 < n; i += 2) {
      lo.push(this.lo[i][1] <= this.lo[i + 1][1] ? this.lo[i] : this.lo[i + 1]);
      hi.push(this.hi[i][1] >= this.hi[i + 1][1] ? this.hi[i] : this.hi[i + 1]);
    }
    if (n % 2) this.cur = { lo: this.lo[n - 1], hi: this.hi[n - 1], n: this.stride };  // half full
    this.lo = lo; this.hi = hi; this.stride *= 2;
  }

  points() {
    if (this.view) return this.view;
    const t = [], y = [];
    const add = (p) => { if (!t.length || p[0] > t[t.length - 1]) { t.push(p[0]); y.push(p[1]); } };
    const bucket = (lo, hi) => { if (lo[0] <= hi[0]) { add(lo); add(hi); } else { add(hi); add(lo); } };
    if (this.first) add(this.first);
    for (let i = 0; i < this.lo.length; i++) bucket(this.lo[i], this.hi[i]);
    if (this.cur) bucket(this.cur.lo, this.cur.hi);
    if (this.last) add(this.last);
    return (this.view = { t, y });
  }

  get t() { return this.points().t; }
  get y() { return this.points().y; }
}

// H(t) and the minimum pairwise distance d(t) of one run over its current epoch: the stored
// metrics (GET /runs/{id}/metrics, in pages), then the frames it streams. Frames that come
// while the stored rows load wait, and join after them (by step: none twice); a step that
// goes back between frames is a reset, which clears the history and loads the new epoch's.
// `changed()` is called whenever there is something new to draw.
export class History {
  static limits = LIMITS;

  // `epoch`: the epoch to load (default: the run's newest)
  constructor(run = null, changed = () => {}, epoch = null) {
    this.run = run;
    this.changed = changed;
    this.wantEpoch = epoch;
    this.gen = 0;          // the load in progress (a newer one, or a closed history, ends it)
    this.epoch = null;     // the epoch loaded
    this.lastFrame = -1;   // the step of the newest frame
    this.clear();
    if (run) this.load();
  }

  get t() { return this.H.t; }

  clear() {
    this.H = new Series(); this.d = new Series();
    this.step = -1;        // the newest step in the series
    this.pending = [];     // frames that came while loading
    this.loading = false;
  }

  close() { this.gen += 1; this.run = null; }  // no load goes on into it

  // a point of step `step`, once: steps only go forward
  add(step, t, H, d) {
    if (step <= this.step) return;
    this.step = step;
    this.H.push(t, H);
    this.d.push(t, d);
  }

  // Load the run's stored metrics (its current epoch) afresh; frames meanwhile wait.
  async load() {
    const gen = ++this.gen, id = this.run;
    this.clear();
    this.loading = true;
    this.changed();
    const current = () => this.gen === gen;
    try {
      const run = await api("GET", `/runs/${id}`);
      if (!current()) return;
      this.epoch = this.wantEpoch == null ? run.epoch : this.wantEpoch;
      let since = null;
      for (;;) {
        const meta = {};
        const q = `epoch=${this.epoch}&limit=${LIMITS.page}${since == null ? "" : `&since_step=${since}`}`;
        const rows = await api("GET", `/runs/${id}/metrics?${q}`, undefined, false, meta);
        if (!current()) return;
        for (const m of rows) this.add(m.step, m.t, m.H, m.min_pairwise_distance);
        this.changed();
        const next = meta.headers && meta.headers.get("x-next-since-step");
        if (next == null || !rows.length) break;
        if (this.pending.length && this.step >= this.pending[0].step) break;  // frames go on
        since = Number(next);
      }
    } catch (e) {
      if (!current()) return;  // (what came is kept; the frames go on from it)
    }
    this.loading = false;
    for (const p of this.pending) this.add(p.step, p.t, p.H, p.d);
    this.pending = [];
    this.changed();
  }

  // A state of the run. Only the stream's frames, which come in order, tell a reset; a
  // state answered by GET /state (`rest`) may be older or newer than the stream's.
  frame(s, rest = false) {
    if (!s || s.run_id !== this.run) return;
    const p = { step: s.step, t: s.t, H: s.H, d: s.metrics ? s.metrics.min_pairwise_distance : null };
    if (!rest) {
      if (p.step < this.lastFrame) this.load();  // a reset: the new epoch from its start
      this.lastFrame = p.step;
    }
    if (this.loading) {
      this.pending.push(p);
      if (this.pending.length > LIMITS.pending) this.pending.shift();
      return;
    }
    this.add(p.step, p.t, p.H, p.d);
    this.changed();
  }

  // `cursor`: a time to mark (s); `parent`: another History drawn under it (a fork's
  // parent, labelled `parentLabel`)
  draw(canvasH, canvasD, { cursor = null, parent = null, parentLabel = "parent" } = {}) {
    const other = (s) => (parent ? [{ xs: parent[s].t, ys: parent[s].y, color: "#9ca3af", label: parentLabel }] : []);
    chart(canvasH, this.H.t, this.H.y, "H", "#2563eb", null, { cursor, others: other("H") });
    chart(canvasD, this.d.t, this.d.y, "min distance (m)", "#dc2626", null, { cursor, others: other("d") });
  }
}
