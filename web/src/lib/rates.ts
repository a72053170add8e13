// Closed-loop rates drawn as SVG: a rate with its Wilson 95 % interval as a bar with whiskers
// (robots.ts's deployment cards, the results page's table), and the results page's two charts —
// success against the training data used, one line per recipe, and success against offline BC-MSE
// (the paper's point: the two disagree) — each point with its interval as a vertical whisker.
import { logTicks, niceTicks } from "./plot";
import { add, PALETTE, svg } from "./study";

export interface Rate { count: number; n: number; rate: number; ci95: [number, number]; }
/** The task's partial success as the API counts it (server/evaluations.py milestone_summary). */
export interface Milestone { name: string; count: number; judged: number; rate: number; ci95: [number, number]; }
export const pct = (v: number) => `${Math.round(100 * v)} %`;

/** ``count``/``n`` as a filled bar from 0 to 100 % with the interval's whiskers; ``what`` names it. */
export function rateBar(r: Rate, what = "success rate", cls = "fill"): SVGSVGElement {
  const [lo, hi] = r.ci95 ?? [0, 1];
  const root = svg(200, 30, `${what} ${pct(r.rate)}, Wilson 95 % interval ${pct(lo)} to ${pct(hi)}`, "rate-bar");
  root.removeAttribute("width");  // the bar takes its CSS width
  root.dataset.count = String(r.count);
  root.dataset.n = String(r.n);
  const X = (v: number) => 4 + 192 * Math.max(0, Math.min(1, v));
  add(root, "rect", { x: 4, y: 6, width: 192, height: 12, rx: 2, class: "track" });
  if (r.n) {
    add(root, "rect", { x: 4, y: 6, width: X(r.rate) - 4, height: 12, rx: 2, class: cls });
    add(root, "line", { x1: X(lo), x2: X(hi), y1: 12, y2: 12, class: "whisker" });
    for (const v of [lo, hi]) add(root, "line", { x1: X(v), x2: X(v), y1: 3, y2: 21, class: "whisker" });
  }
  for (const v of [0, 0.5, 1]) {
    add(root, "text", { x: X(v), y: 29, class: "tick", "text-anchor": v === 0 ? "start" : v === 1 ? "end" : "middle" }, pct(v));
  }
  return root;
}

export interface RatePoint { x: number; rate: Rate; label: string; }
export interface RateSeries { name: string; points: RatePoint[]; }
export interface RateChartOptions { xLabel: string; xFormat: (x: number) => string; log?: boolean; lines?: boolean; cls: string; }

/** Rates (y, 0–100 %) against ``x``, one colour per series, each point's Wilson interval as a
 * whisker; ``lines`` joins a series' points in x order. Returns the chart and its legend. */
export function rateChart(series: RateSeries[], o: RateChartOptions): { chart: SVGSVGElement; legend: HTMLElement } {
  const W = 560, H = 300, L = 58, R = 24, T = 14, B = 50;
  const xs = series.flatMap((s) => s.points.map((p) => p.x)).filter((x) => Number.isFinite(x) && (!o.log || x > 0));
  const n = series.reduce((k, s) => k + s.points.length, 0);
  const root = svg(W, H, `${n} closed-loop success rates against ${o.xLabel}`, `rate-chart ${o.cls}`);
  let x0 = Math.min(...xs), x1 = Math.max(...xs);
  if (!xs.length) { x0 = 0; x1 = 1; }
  const log = !!o.log && x1 / x0 >= 4;
  if (x0 === x1) { const d = log ? x0 * 0.5 : Math.abs(x0) * 0.25 || 0.5; x0 -= d; x1 += d; }
  const pad = log ? Math.log(x1 / x0) * 0.06 : (x1 - x0) * 0.06;
  const tx = (x: number) => (log ? Math.log(x) : x), lo = tx(x0) - pad, hi = tx(x1) + pad;
  const Xc = (x: number) => L + ((tx(x) - lo) / (hi - lo)) * (W - L - R);
  const Y = (v: number) => T + (H - T - B) * (1 - v);
  for (const v of [0, 0.25, 0.5, 0.75, 1]) {
    add(root, "line", { x1: L, x2: W - R, y1: Y(v), y2: Y(v), class: "grid-line" });
    add(root, "text", { x: L - 6, y: Y(v) + 4, "text-anchor": "end", class: "tick y-tick" }, pct(v));
  }
  const ticks = log ? logTicks(x0, x1) : niceTicks(x0, x1, 5);
  for (const x of ticks) {
    add(root, "line", { x1: Xc(x), x2: Xc(x), y1: H - B, y2: H - B + 5, class: "tick-line" });
    add(root, "text", { x: Xc(x), y: H - B + 18, "text-anchor": "middle", class: "tick x-tick" }, o.xFormat(x));
  }
  add(root, "line", { x1: L, x2: W - R, y1: H - B, y2: H - B, class: "axis-line" });
  add(root, "line", { x1: L, x2: L, y1: T, y2: H - B, class: "axis-line" });
  add(root, "text", { x: (L + W - R) / 2, y: H - 10, "text-anchor": "middle", class: "axis-title" },
    `${o.xLabel}${log ? " (log scale)" : ""}`);
  add(root, "text", { x: 14, y: (T + H - B) / 2, "text-anchor": "middle", class: "axis-title",
    transform: `rotate(-90 14 ${(T + H - B) / 2})` }, "closed-loop success");
  const legend = document.createElement("ul");
  legend.className = "study-legend small";
  series.forEach((s, k) => {
    const colour = PALETTE[k % PALETTE.length];
    const g = add(root, "g", { class: "series", "data-series": s.name });
    const pts = s.points.filter((p) => Number.isFinite(p.x) && (!log || p.x > 0)).sort((a, b) => a.x - b.x);
    const dx = (k - (series.length - 1) / 2) * 5;  // series side by side, so whiskers at one x stay apart
    const X = (x: number) => Xc(x) + dx;
    if (o.lines && pts.length > 1) {
      add(g, "polyline", { points: pts.map((p) => `${X(p.x).toFixed(1)},${Y(p.rate.rate).toFixed(1)}`).join(" "),
        fill: "none", stroke: colour, "stroke-width": 2 });
    }
    for (const p of pts) {
      const [a, b] = p.rate.ci95;
      const w = add(g, "g", { class: "point", "data-x": p.x, "data-rate": p.rate.rate, "data-count": p.rate.count, "data-n": p.rate.n });
      add(w, "line", { x1: X(p.x), x2: X(p.x), y1: Y(a), y2: Y(b), stroke: colour, class: "whisker" });
      for (const v of [a, b]) add(w, "line", { x1: X(p.x) - 4, x2: X(p.x) + 4, y1: Y(v), y2: Y(v), stroke: colour, class: "whisker" });
      add(w, "circle", { cx: X(p.x), cy: Y(p.rate.rate), r: 4, fill: colour });
      add(w, "title", {}, `${p.label}: ${p.rate.count}/${p.rate.n} = ${pct(p.rate.rate)}, Wilson 95 % ${pct(a)}–${pct(b)}`);
    }
    const li = document.createElement("li"), sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = colour;
    li.append(sw, s.name);
    legend.append(li);
  });
  if (!n) add(root, "text", { x: (L + W - R) / 2, y: (T + H - B) / 2, "text-anchor": "middle", class: "tick" }, "nothing deployed yet");
  return { chart: root, legend };
}
