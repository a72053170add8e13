// A policy study's charts, drawn as SVG from its stored runs (GET /api/jobs/{id}/study): the paper's
// heatmap of BC-MSE over augmentation pairs (the diagonal: one augmentation alone; "none" beside it)
// and the data-fraction curve (BC-MSE against the share of the training split, one line per
// augmentation set). The means are workers/study.py's summarise() over the runs finished so far —
// over seeds and data fractions for the heatmap, over seeds for the curve — so a running study
// shows its partial grid.

export interface StudyRun {
  name: string; augmentations: string[]; fraction: number; seed: number; split?: string;
  bc_mse?: { value: number; ci95?: [number, number] }; random_bc_mse?: { value: number }; skipped?: string;
}
export interface StudySummary {
  names: string[];                      // the augmentations that occur, in core.training's order
  heat: (number | null)[][];            // heat[i][j]: mean BC-MSE of {names[i], names[j]}; i == j alone
  counts: number[][];                   // runs behind each cell
  none: number | null;                  // without augmentation
  curve: Map<string, [number, number][]>;  // "crop+flip" → [fraction, mean BC-MSE] by fraction
  random: number | null;                // random actions' BC-MSE, for scale
  done: number; skipped: string[];
}

const ORDER = ["crop", "jitter", "rotate", "cutout", "flip"];  // core/training.py AUGMENTATIONS
const SVG = "http://www.w3.org/2000/svg";
const mean = (v: number[]) => v.reduce((a, b) => a + b, 0) / v.length;

export function summarise(runs: StudyRun[]): StudySummary {
  const done = runs.filter((r) => !r.skipped && r.bc_mse);
  const seen = new Set(done.flatMap((r) => r.augmentations));
  const names = [...ORDER.filter((a) => seen.has(a)), ...[...seen].filter((a) => !ORDER.includes(a)).sort()];
  const heat = names.map(() => names.map(() => null as number | null));
  const counts = names.map(() => names.map(() => 0));
  names.forEach((a, i) => names.forEach((b, j) => {
    const vals = done.filter((r) => {
      const s = new Set(r.augmentations);
      return s.size === new Set([a, b]).size && s.has(a) && s.has(b);
    }).map((r) => r.bc_mse!.value);
    if (vals.length) { heat[i][j] = mean(vals); counts[i][j] = vals.length; }
  }));
  const none = done.filter((r) => !r.augmentations.length).map((r) => r.bc_mse!.value);
  const byKey = new Map<string, Map<number, number[]>>();
  for (const r of done) {
    const key = r.augmentations.join("+") || "none";
    const m = byKey.get(key) ?? new Map<number, number[]>();
    m.set(r.fraction, [...(m.get(r.fraction) ?? []), r.bc_mse!.value]);
    byKey.set(key, m);
  }
  const curve = new Map([...byKey].map(([k, m]) =>
    [k, [...m].sort((a, b) => a[0] - b[0]).map(([f, v]) => [f, mean(v)] as [number, number])]));
  const random = done.map((r) => r.random_bc_mse?.value).filter((v): v is number => typeof v === "number");
  return { names, heat, counts, none: none.length ? mean(none) : null, curve, random: random.length ? mean(random) : null,
    done: done.length, skipped: runs.filter((r) => r.skipped).map((r) => r.name) };
}

export function svg(w: number, h: number, label: string, cls: string): SVGSVGElement {
  const s = document.createElementNS(SVG, "svg");
  s.setAttribute("viewBox", `0 0 ${w} ${h}`);
  s.setAttribute("width", String(w));  // its own size at most (CSS shrinks it to fit, never enlarges it)
  s.setAttribute("class", cls);
  s.setAttribute("role", "img");
  s.setAttribute("aria-label", label);
  return s;
}

export function add(parent: Element, tag: string, attrs: Record<string, string | number>, text?: string): SVGElement {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  if (text != null) e.textContent = text;
  parent.append(e);
  return e;
}

/** Three significant digits, the way the cells and ticks print BC-MSE. */
export const fmt3 = (v: number) => (Math.abs(v) >= 100 ? v.toFixed(0) : v.toPrecision(3));

// viridis at five stops: perceptually even, readable in grey; dark is low BC-MSE (better)
const STOPS = ["#440154", "#3b528b", "#21918c", "#5ec962", "#fde725"];

function colourAt(t: number): string {
  const x = Math.max(0, Math.min(1, t)) * (STOPS.length - 1), k = Math.min(Math.floor(x), STOPS.length - 2);
  const [a, b] = [STOPS[k], STOPS[k + 1]].map((c) => [1, 3, 5].map((i) => parseInt(c.slice(i, i + 2), 16)));
  return `rgb(${a.map((v, i) => Math.round(v + (b[i] - v) * (x - k))).join(",")})`;
}

/** The heatmap: lower triangle of augmentation pairs, the value printed in each cell, the "none"
 * cell for reference, and a colour legend from the lowest to the highest value shown. */
export function heatmap(s: StudySummary, id: string): SVGSVGElement {
  const n = s.names.length, cell = 58, left = 70, top = 10, legendW = 16;
  const values = [...s.heat.flat(), s.none].filter((v): v is number => v != null);
  const lo = Math.min(...values), hi = Math.max(...values);
  const t = (v: number) => (hi > lo ? (v - lo) / (hi - lo) : 0.5);
  const gridW = left + n * cell, w = gridW + 110, h = top + (n + 1) * cell + 40;
  const root = svg(w, h, `BC-MSE heatmap over ${n} augmentations and their pairs, from ${fmt3(lo)} to ${fmt3(hi)}`,
    "study-heatmap");
  const drawCell = (x: number, y: number, v: number | null, title: string, key: string) => {
    const g = add(root, "g", { class: "cell", "data-cell": key, "data-value": v == null ? "" : v });
    add(g, "rect", { x, y, width: cell - 2, height: cell - 2, rx: 3, fill: v == null ? "#eef1f4" : colourAt(t(v)) });
    add(g, "text", { x: x + (cell - 2) / 2, y: y + cell / 2 + 4, "text-anchor": "middle",
      class: v == null ? "cell-text missing" : t(v) < 0.6 ? "cell-text light" : "cell-text dark" }, v == null ? "—" : fmt3(v));
    add(g, "title", {}, title);
  };
  s.names.forEach((a, i) => {
    add(root, "text", { x: left - 6, y: top + i * cell + cell / 2 + 4, "text-anchor": "end", class: "axis-label" }, a);
    add(root, "text", { x: left + i * cell + cell / 2, y: top + n * cell + 14, "text-anchor": "middle", class: "axis-label" }, a);
    for (let j = 0; j <= i; j++) {
      const v = s.heat[i][j], pair = i === j ? `${a} alone` : `${s.names[j]} + ${a}`;
      drawCell(left + j * cell, top + i * cell, v,
        v == null ? `${pair}: not in this study (yet)` : `${pair}: BC-MSE ${fmt3(v)} (mean of ${s.counts[i][j]} runs)`,
        i === j ? a : `${s.names[j]}+${a}`);
    }
  });
  const ny = top + n * cell + 24;
  add(root, "text", { x: left - 6, y: ny + cell / 2 + 4, "text-anchor": "end", class: "axis-label" }, "none");
  drawCell(left, ny, s.none, s.none == null ? "no augmentation: not in this study (yet)" : `no augmentation: BC-MSE ${fmt3(s.none)}`, "none");
  // the legend: a vertical bar, low (better) at the bottom
  const lx = gridW + 24, ly = top, lh = n * cell - 2;
  const grad = add(add(root, "defs", {}), "linearGradient", { id: `heat-${id}`, x1: 0, y1: 1, x2: 0, y2: 0 });
  STOPS.forEach((c, k) => add(grad, "stop", { offset: `${(100 * k) / (STOPS.length - 1)}%`, "stop-color": c }));
  add(root, "rect", { x: lx, y: ly, width: legendW, height: lh, fill: `url(#heat-${id})`, class: "legend-bar" });
  for (const f of [0, 0.5, 1]) {
    const y = ly + lh * (1 - f);
    add(root, "line", { x1: lx + legendW, x2: lx + legendW + 4, y1: y, y2: y, class: "tick-line" });
    add(root, "text", { x: lx + legendW + 7, y: y + 4, class: "tick legend-tick" }, fmt3(lo + (hi - lo) * f));
  }
  add(root, "text", { x: lx - 4, y: ly + lh + 18, class: "axis-title" }, "BC-MSE");
  add(root, "text", { x: lx - 4, y: ly + lh + 32, class: "tick" }, "lower is better");
  return root;
}

export const PALETTE = ["#1565c0", "#ef6c00", "#2e7d32", "#c2185b", "#6a1b9a", "#00838f", "#8d6e63", "#546e7a"];

function niceStep(span: number, ticks = 4): number {
  const raw = span / ticks, p = 10 ** Math.floor(Math.log10(raw)), m = raw / p;
  return (m <= 1 ? 1 : m <= 2 ? 2 : m <= 5 ? 5 : 10) * p;
}

/** BC-MSE against the training fraction: x in % of the training split (log scale when the
 * fractions span 4× or more), y from 0; one line per augmentation set, random actions dashed. */
export function fractionCurve(s: StudySummary): { chart: SVGSVGElement; legend: HTMLElement } {
  const W = 560, H = 300, L = 68, R = 30, T = 14, B = 50;
  const fr = [...new Set([...s.curve.values()].flatMap((pts) => pts.map((p) => p[0])))].sort((a, b) => a - b);
  const ys = [...s.curve.values()].flatMap((pts) => pts.map((p) => p[1]));
  const root = svg(W, H, `BC-MSE against the training fraction for ${s.curve.size} augmentation sets`, "study-curve");
  const log = fr.length > 1 && fr[fr.length - 1] / fr[0] >= 4;
  const f0 = fr[0] ?? 1, f1 = fr[fr.length - 1] ?? 1;
  const xs = (f: number) => f0 === f1 ? (L + W - R) / 2
    : L + (W - L - R) * (log ? Math.log(f / f0) / Math.log(f1 / f0) : (f - f0) / (f1 - f0));
  // random actions are drawn for scale when they fit within 3× the runs' worst; else named in the legend
  const yRuns = Math.max(...ys, 0), showRandom = s.random != null && s.random <= 3 * yRuns;
  const yTop = Math.max(yRuns, showRandom ? s.random! : 0) * 1.08 || 1, step = niceStep(yTop);
  const yMax = Math.ceil(yTop / step - 1e-9) * step, decimals = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
  const yv = (v: number) => T + (H - T - B) * (1 - v / yMax);
  for (let v = 0; v <= yMax + 1e-12; v += step) {
    add(root, "line", { x1: L, x2: W - R, y1: yv(v), y2: yv(v), class: "grid-line" });
    add(root, "text", { x: L - 6, y: yv(v) + 4, "text-anchor": "end", class: "tick y-tick" }, v.toFixed(decimals));
  }
  for (const f of fr) {
    add(root, "line", { x1: xs(f), x2: xs(f), y1: H - B, y2: H - B + 5, class: "tick-line" });
    add(root, "text", { x: xs(f), y: H - B + 18, "text-anchor": "middle", class: "tick x-tick" }, `${+(100 * f).toPrecision(3)} %`);
  }
  add(root, "line", { x1: L, x2: W - R, y1: H - B, y2: H - B, class: "axis-line" });
  add(root, "line", { x1: L, x2: L, y1: T, y2: H - B, class: "axis-line" });
  add(root, "text", { x: (L + W - R) / 2, y: H - 10, "text-anchor": "middle", class: "axis-title" },
    `training data, % of the training split${log ? " (log scale)" : ""}`);
  add(root, "text", { x: 14, y: (T + H - B) / 2, "text-anchor": "middle", class: "axis-title",
    transform: `rotate(-90 14 ${(T + H - B) / 2})` }, "BC-MSE, held-out split");
  const legend = document.createElement("ul");
  legend.className = "study-legend small";
  if (s.random != null) {
    if (showRandom) add(root, "line", { x1: L, x2: W - R, y1: yv(s.random), y2: yv(s.random), class: "random-line" });
    const li = document.createElement("li"), sw = document.createElement("span");
    sw.className = "swatch random";
    li.append(sw, `random actions: ${fmt3(s.random)}${showRandom ? "" : ` (above the axis, ${fmt3(s.random / yRuns)}× the worst run)`}`);
    legend.append(li);
  }
  [...s.curve].forEach(([key, pts], k) => {
    const colour = PALETTE[k % PALETTE.length], dash = k >= PALETTE.length ? "6 3" : "";
    const g = add(root, "g", { class: "series", "data-series": key });
    add(g, "polyline", { points: pts.map(([f, v]) => `${xs(f).toFixed(1)},${yv(v).toFixed(1)}`).join(" "), fill: "none",
      stroke: colour, "stroke-width": 2, "stroke-dasharray": dash });
    for (const [f, v] of pts) {
      const c = add(g, "circle", { cx: xs(f), cy: yv(v), r: 3.5, fill: colour, "data-fraction": f, "data-value": v });
      add(c, "title", {}, `${key} at ${+(100 * f).toPrecision(3)} %: BC-MSE ${fmt3(v)}`);
    }
    const li = document.createElement("li");
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = colour;
    li.append(sw, key);
    legend.append(li);
  });
  return { chart: root, legend };
}
