// The metric charts: a line (with an optional +- band) over time, and the selected run's
// history of H and the minimum distance.

export function chart(canvas, xs, ys, label, color, band) {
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

// H(t) and the minimum pairwise distance d(t) of one run, the newest 5000 points
export class History {
  constructor() { this.t = []; this.H = []; this.d = []; }

  push(t, H, d) {
    const n = this.t.length;
    if (n && t <= this.t[n - 1]) {
      if (t < this.t[n - 1]) { this.t = []; this.H = []; this.d = []; } else return;  // a reset
    }
    this.t.push(t); this.H.push(H); this.d.push(d);
    if (this.t.length > 5000) { this.t.shift(); this.H.shift(); this.d.shift(); }
  }

  draw(canvasH, canvasD) {
    chart(canvasH, this.t, this.H, "H", "#2563eb");
    chart(canvasD, this.t, this.d, "min distance (m)", "#dc2626");
  }
}
