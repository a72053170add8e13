// Line plots on a canvas: axes with "nice" ticks, axis labels, a legend, an optional log-scaled y
// axis, a zero line, shaded x ranges and a cursor. Sized from the canvas's CSS box and drawn at the
// screen's pixel density, so the same call looks sharp on a phone and on a desk monitor. What was
// drawn is also written on the canvas's data attributes (ticks, zero line, cursor), for tests.

export type Point = [number, number];
export interface Series {
  name: string; colour: string; points: Point[]; dash?: number[]; width?: number;
  step?: boolean;  // a state that holds until the next point (on/off): drawn as steps, not slopes
}
export interface PlotOptions {
  xLabel: string;
  yLabel: string;
  log?: boolean | "auto";  // "auto": log when every value is positive and they span over 20×
  cursor?: number | null;  // an x value marked by a vertical line
  empty?: string;          // the text shown when no series has a point
  xMin?: number; xMax?: number;
  yZero?: boolean;         // include y = 0 in the range (signed quantities)
  legend?: boolean;        // false where the page explains the colours (small multiples)
  xInteger?: boolean;      // x counts things (steps, frames): whole-number ticks only
  yMin?: number; yMax?: number;   // a fixed y range: the quantity's own scale (0–255 grey levels)
  yTicks?: [number, string][];    // named y ticks for states (0 "open", 1 "closed")
  bands?: [number, number][];     // x ranges shaded red behind the lines (flagged frames)
}
// What a caller needs to map pointer positions back to data (click to seek).
export interface PlotFrame { xAt(clientX: number): number; log: boolean; }

const FONT = "12px system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif";
const PAD = { left: 58, right: 14, top: 12, bottom: 40 };

/** Ticks at 1, 2 or 5 × 10^k covering [lo, hi], about ``count`` of them. */
export function niceTicks(lo: number, hi: number, count = 5, minStep = 0): number[] {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / Math.max(1, count), mag = 10 ** Math.floor(Math.log10(raw));
  const step = Math.max(minStep, [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) ?? 10 * mag);
  const out: number[] = [];
  for (let v = Math.ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

export function logTicks(lo: number, hi: number): number[] {
  const a = Math.floor(Math.log10(lo)), b = Math.ceil(Math.log10(hi)), out: number[] = [];
  const mults = b - a <= 2 ? [1, 2, 5] : [1];
  for (let k = a; k <= b; k++) for (const m of mults) { const v = m * 10 ** k; if (v >= lo * 0.999 && v <= hi * 1.001) out.push(v); }
  return out.length >= 2 ? out : [lo, hi];
}

export function fmtTick(v: number): string {
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e4 || a < 1e-3) return v.toExponential(0).replace("e+", "e");
  if (a >= 100) return v.toFixed(0);
  return String(Number(v.toPrecision(3)));
}

/** Draw ``series`` into ``canvas``; returns how to map a pointer's x back to data. */
export function linePlot(canvas: HTMLCanvasElement, series: Series[], opts: PlotOptions): PlotFrame {
  const dpr = window.devicePixelRatio || 1;
  const cssW = canvas.clientWidth || 480, cssH = canvas.clientHeight || 240;
  if (canvas.width !== Math.round(cssW * dpr) || canvas.height !== Math.round(cssH * dpr)) {
    canvas.width = Math.round(cssW * dpr); canvas.height = Math.round(cssH * dpr);
  }
  const ctx = canvas.getContext("2d")!;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, cssW, cssH);
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, cssW, cssH);
  ctx.font = FONT;
  const x0 = PAD.left, x1 = cssW - PAD.right, y0 = PAD.top, y1 = cssH - PAD.bottom;
  const all = series.flatMap((s) => s.points).filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
  const ys = all.map((p) => p[1]);
  let xlo = opts.xMin ?? Math.min(...all.map((p) => p[0])), xhi = opts.xMax ?? Math.max(...all.map((p) => p[0]));
  if (!Number.isFinite(xlo) || !Number.isFinite(xhi)) { xlo = 0; xhi = 1; }
  if (xhi <= xlo) xhi = xlo + 1;
  let ylo = ys.length ? Math.min(...ys) : 0, yhi = ys.length ? Math.max(...ys) : 1;
  if (opts.yMin != null) ylo = opts.yMin;
  if (opts.yMax != null) yhi = opts.yMax;
  const log = opts.log === true ? ys.every((v) => v > 0)
    : opts.log === "auto" ? ys.length > 1 && ylo > 0 && yhi / ylo > 20 : false;
  if (opts.yZero && !log) { ylo = Math.min(ylo, 0); yhi = Math.max(yhi, 0); }
  if (yhi <= ylo) { const d = Math.abs(ylo) * 0.1 || 1; ylo -= d; yhi += d; }
  const tf = (v: number) => (log ? Math.log10(v) : v);
  let tlo = tf(ylo), thi = tf(yhi);
  const margin = (thi - tlo) * 0.06; tlo -= log ? margin : (opts.yZero && ylo === 0 ? 0 : margin); thi += margin;
  const xOf = (x: number) => x0 + ((x - xlo) / (xhi - xlo)) * (x1 - x0);
  const yOf = (y: number) => y1 - ((tf(y) - tlo) / (thi - tlo)) * (y1 - y0);

  ctx.fillStyle = "rgba(229,57,53,.16)";
  for (const [a, b] of opts.bands ?? []) {
    const xa = Math.max(x0, xOf(a)), xb = Math.min(x1, xOf(b));
    if (xb >= x0 && xa <= x1) ctx.fillRect(xa, y0, Math.max(2, xb - xa), y1 - y0);
  }
  // grid and ticks
  ctx.strokeStyle = "#e8ebee"; ctx.fillStyle = "#5f6b73"; ctx.lineWidth = 1;
  const yt: [number, string][] = opts.yTicks ?? (log ? logTicks(10 ** tlo, 10 ** thi)
    : niceTicks(tlo, thi, Math.max(2, Math.round((y1 - y0) / 40)))).map((v) => [v, fmtTick(v)]);
  const yDrawn: string[] = [];
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (const [v, label] of yt) {
    const y = yOf(v); if (y < y0 - 1 || y > y1 + 1) continue;
    ctx.beginPath(); ctx.moveTo(x0, y); ctx.lineTo(x1, y); ctx.stroke();
    ctx.fillText(label, x0 - 6, y);
    yDrawn.push(label);
  }
  const xt = niceTicks(xlo, xhi, Math.max(2, Math.round((x1 - x0) / 70)), opts.xInteger ? 1 : 0);
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const v of xt) {
    const x = xOf(v);
    ctx.beginPath(); ctx.moveTo(x, y0); ctx.lineTo(x, y1); ctx.stroke();
    ctx.fillText(fmtTick(v), x, y1 + 5);
  }
  // zero: a line of its own inside the range, or the x axis itself when the range starts there
  let zero = "none";
  if (opts.yZero && !log && ylo < 0 && yhi > 0) {
    ctx.strokeStyle = "#7d8a94"; ctx.beginPath(); ctx.moveTo(x0, yOf(0)); ctx.lineTo(x1, yOf(0)); ctx.stroke();
    zero = "line";
  } else if (!log && Math.abs(yOf(0) - y1) < 0.5) zero = "axis";
  ctx.strokeStyle = "#5f6b73"; ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x0, y1); ctx.lineTo(x1, y1); ctx.stroke();
  // axis labels
  ctx.fillStyle = "#1d2327"; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  ctx.fillText(opts.xLabel, (x0 + x1) / 2, cssH - 3);
  ctx.save(); ctx.translate(13, (y0 + y1) / 2); ctx.rotate(-Math.PI / 2); ctx.textBaseline = "middle";
  ctx.fillText(opts.yLabel + (log ? " (log scale)" : ""), 0, 0); ctx.restore();

  // the lines, clipped to the plot area
  ctx.save(); ctx.beginPath(); ctx.rect(x0, y0 - 2, x1 - x0, y1 - y0 + 4); ctx.clip();
  for (const s of series) {
    const pts = s.points.filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y) && (!log || y > 0));
    if (!pts.length) continue;
    ctx.strokeStyle = s.colour; ctx.lineWidth = s.width ?? 1.8; ctx.setLineDash(s.dash ?? []); ctx.lineJoin = "round";
    ctx.beginPath();
    pts.forEach(([x, y], i) => {
      if (!i) { ctx.moveTo(xOf(x), yOf(y)); return; }
      if (s.step) ctx.lineTo(xOf(x), yOf(pts[i - 1][1]));
      ctx.lineTo(xOf(x), yOf(y));
    });
    ctx.stroke();
    if (pts.length === 1) { ctx.fillStyle = s.colour; ctx.beginPath(); ctx.arc(xOf(pts[0][0]), yOf(pts[0][1]), 3, 0, 7); ctx.fill(); }
  }
  ctx.setLineDash([]);
  if (opts.cursor != null && Number.isFinite(opts.cursor)) {
    ctx.strokeStyle = "#1d2327"; ctx.lineWidth = 1; ctx.beginPath();
    ctx.moveTo(xOf(opts.cursor), y0); ctx.lineTo(xOf(opts.cursor), y1); ctx.stroke();
  }
  ctx.restore();

  if (!all.length) {
    ctx.fillStyle = "#5f6b73"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    ctx.fillText(opts.empty ?? "no data yet", (x0 + x1) / 2, (y0 + y1) / 2);
  }
  if (opts.legend !== false) legend(ctx, series.filter((s) => s.points.length), x1, y0);
  canvas.dataset.points = String(all.length);
  canvas.dataset.log = String(log);
  canvas.dataset.xTicks = xt.map(fmtTick).join(" ");
  canvas.dataset.yTicks = yDrawn.join(" | ");
  canvas.dataset.zero = zero;
  canvas.dataset.cursor = opts.cursor != null && Number.isFinite(opts.cursor) ? String(opts.cursor) : "";
  canvas.dataset.axes = `${opts.xLabel} | ${opts.yLabel}`;
  return {
    log,
    xAt(clientX: number): number {
      const r = canvas.getBoundingClientRect();
      return xlo + ((clientX - r.left - x0) / (x1 - x0)) * (xhi - xlo);
    },
  };
}

function legend(ctx: CanvasRenderingContext2D, series: Series[], right: number, top: number): void {
  if (!series.length) return;
  const row = 17, sample = 22, w = Math.max(...series.map((s) => ctx.measureText(s.name).width)) + sample + 18;
  const x = right - w - 4, y = top + 4;
  ctx.fillStyle = "rgba(255,255,255,.88)"; ctx.strokeStyle = "#d5dade"; ctx.lineWidth = 1;
  ctx.fillRect(x, y, w, row * series.length + 6); ctx.strokeRect(x, y, w, row * series.length + 6);
  ctx.textAlign = "left"; ctx.textBaseline = "middle";
  series.forEach((s, i) => {
    const cy = y + 3 + row * i + row / 2;
    ctx.strokeStyle = s.colour; ctx.lineWidth = s.width ?? 1.8; ctx.setLineDash(s.dash ?? []);
    ctx.beginPath(); ctx.moveTo(x + 6, cy); ctx.lineTo(x + 6 + sample, cy); ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = "#1d2327"; ctx.fillText(s.name, x + 12 + sample, cy);
  });
}
