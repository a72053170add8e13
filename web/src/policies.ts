// The policies page (admins): training runs with their progress and live loss curves (cancel while
// they run), the versioned registry with offline metrics (accept or reject a version), and for one
// version its curves and its predicted against recorded actions over a held-out episode's frames;
// policy studies with the paper's augmentation heatmap and the data-fraction curve (lib/study.ts).
import { api, ApiError, currentUser, el } from "./lib/api";
import {
  $, chip, Curves, Dataset, drawTranslation, FINISHED, fitCanvas, fmtDate, fmtNum, gripperWord, Job, metric, METRIC_NAMES,
  Policy, Predictions, showJobState, signed,
} from "./lib/ml";
import { linePlot, PlotFrame, Series } from "./lib/plot";
import { fractionCurve, heatmap, StudyRun, summarise } from "./lib/study";

const params = new URLSearchParams(location.search);
const focusJob = Number(params.get("job")) || null;
let selected: number | null = Number(params.get("version")) || null;
let policies: Policy[] = [];
const datasetVersion = new Map<number, number>();
const COLOURS = { train: "#1565c0", val: "#ef6c00", rec: "#0097a7", pred: "#c2185b", recArrow: "#00e5ff", predArrow: "#ff4fd8" };

// --- training runs ------------------------------------------------------------------------------

interface Run { job: Job; curves: Curves | null; card: HTMLElement; fetchedFinal: boolean; }
const runs = new Map<number, Run>();

const dsName = (id: unknown) => typeof id === "number" ? (datasetVersion.has(id) ? `dataset v${datasetVersion.get(id)}` : `dataset #${id}`) : "?";

function curveSeries(c: Curves | null): Series[] {
  return [{ name: "training loss", colour: COLOURS.train, points: c?.train ?? [] },
    { name: "validation loss", colour: COLOURS.val, points: c?.val ?? [], width: 2.4 }];
}

// The x axis follows the steps done so far (the progress bar shows how far that is of the run), so a
// long run's first steps are not squeezed against the axis.
function drawCurves(canvas: HTMLCanvasElement, c: Curves | null): void {
  const last = Math.max(0, ...(c?.train ?? []).map((p) => p[0]), ...(c?.val ?? []).map((p) => p[0]));
  linePlot(canvas, curveSeries(c), { xLabel: "training step", yLabel: "loss", log: "auto", xMin: 0, xMax: Math.max(last, 8),
    xInteger: true, empty: "waiting for the first training steps…" });
}

function runCard(job: Job): HTMLElement {
  const p = job.params as Record<string, unknown>;
  const augs = Array.isArray(p.augmentations) ? (p.augmentations.length ? p.augmentations.join(", ") : "no augmentation") : "default augmentations";
  const cancel = el("button", { type: "button", class: "cancel secondary" }, "Cancel");
  cancel.addEventListener("click", () => cancelJob(job.id));
  return el("article", { class: "job", "data-job": String(job.id) },
    el("div", { class: "job-head" }, el("strong", {}, `Job #${job.id} · ${p.model ?? "paper"} on ${dsName(p.dataset_id)}`),
      el("span", { class: "badge" }), cancel),
    el("p", { class: "muted small" }, [p.steps != null ? `${p.steps} steps` : "", p.batch_size != null ? `batch ${p.batch_size}` : "",
      p.lr != null ? `lr ${p.lr}` : "", augs, p.fraction != null ? `${Math.round(100 * Number(p.fraction))} % of train` : ""]
      .filter(Boolean).join(" · ")),
    el("progress", { max: "1", value: "0" }),
    el("p", { class: "job-message small" }),
    el("canvas", { class: "chart curve", role: "img", "aria-label": `loss curves of job ${job.id}` }));
}

function updateCard(r: Run): void {
  const { job, card } = r;
  showJobState(card, job);
  const msg = card.querySelector(".job-message")!;
  const version = job.result?.version;
  if (job.status === "succeeded" && typeof version === "number") {
    const a = el("a", { href: `?version=${version}`, class: "policy-link" }, `policy v${version}`);
    a.addEventListener("click", (e) => { e.preventDefault(); select(version); });
    msg.replaceChildren("Finished: ", a, job.finished_at ? ` · ${fmtDate(job.finished_at)}` : "");
  } else if (job.status === "failed") {
    msg.replaceChildren(el("span", { class: "bad" }, `Failed: ${job.error ?? job.message}`));
  } else if (job.status === "cancelled") {
    const at = job.message.replace(/ ETA .*$/, "");
    msg.replaceChildren(el("span", { class: "muted" }, `Cancelled${at.startsWith("step") ? ` at ${at}` : ""}`));
  } else {
    msg.textContent = job.message || (job.status === "queued" ? "waiting for a gpu-queue worker…" : "starting…");
  }
  drawCurves(card.querySelector("canvas")!, r.curves);
}

async function cancelJob(id: number): Promise<void> {
  try {
    const j = await api<Job>(`/jobs/${id}/cancel`, { method: "POST" });
    const r = runs.get(id);
    if (r) { r.job = j; updateCard(r); }
  } catch (e) {
    $("jobs-note").textContent = (e as Error).message; $("jobs-note").className = "bad";
  }
}

async function pollRuns(): Promise<void> {
  const page = await api<{ items: Job[]; total: number }>("/jobs?kind=train_policy&limit=6");
  const list = page.items;
  if (focusJob && !list.some((j) => j.id === focusJob)) {
    try { list.push(await api<Job>(`/jobs/${focusJob}`)); } catch { /* gone */ }
  }
  let finishedNow = false;
  for (const job of list) {
    let r = runs.get(job.id);
    if (!r) {
      r = { job, curves: null, card: runCard(job), fetchedFinal: false };
      runs.set(job.id, r);
    } else if (!FINISHED.has(r.job.status) && FINISHED.has(job.status)) finishedNow = true;
    r.job = job;
    if (!r.fetchedFinal && job.status !== "queued") {
      try { r.curves = await api<Curves>(`/jobs/${job.id}/curves`); } catch { /* next tick */ }
      r.fetchedFinal = FINISHED.has(job.status);
    }
    updateCard(r);
  }
  const box = $("jobs"), order = [...runs.values()].sort((a, b) => b.job.id - a.job.id).slice(0, 6);
  if (order.map((r) => r.card).some((c, i) => box.children[i] !== c) || box.children.length !== order.length)
    box.replaceChildren(...order.map((r) => r.card));
  const active = order.filter((r) => !FINISHED.has(r.job.status)).length;
  $("jobs-note").className = "muted";
  $("jobs-note").textContent = order.length
    ? `${active} running or queued · ${page.total} training run${page.total === 1 ? "" : "s"} in all; curves refresh every few seconds.`
    : "No training runs yet: start one from a dataset on the datasets page.";
  if (focusJob) runs.get(focusJob)?.card.classList.add("focus");
  if (finishedNow) await loadPolicies();
}

// --- studies ------------------------------------------------------------------------------------
// Each study's stored runs are fetched while it runs (every few seconds) and once more when it
// ends; the charts are redrawn only when a run was added.

interface Study { job: Job; card: HTMLElement; runs: number; fetchedFinal: boolean; }
const studies = new Map<number, Study>();
const STUDY_POLL_MS = 5000;

function studyCard(job: Job): HTMLElement {
  const p = job.params as Record<string, unknown>;
  const grid = Array.isArray(p.grid) ? `${p.grid.length} augmentation sets` : `grid “${p.grid ?? "pairs"}”`;
  const fr = Array.isArray(p.fractions) ? p.fractions.map((f) => `${+(100 * Number(f)).toPrecision(3)} %`).join(", ") : "100 %";
  const seeds = Array.isArray(p.seeds) ? p.seeds.length : 1;
  const cancel = el("button", { type: "button", class: "cancel secondary" }, "Cancel");
  cancel.addEventListener("click", () => cancelJob(job.id));
  return el("article", { class: "job study", "data-job": String(job.id) },
    el("div", { class: "job-head" }, el("strong", {}, `Study #${job.id} · ${p.model ?? "paper"} on ${dsName(p.dataset_id)}`),
      el("span", { class: "badge" }), cancel),
    el("p", { class: "muted small" }, [grid, `fractions ${fr}`, `${seeds} seed${seeds === 1 ? "" : "s"}`,
      p.steps != null ? `${p.steps} steps a run` : ""].filter(Boolean).join(" · ")),
    el("progress", { max: "1", value: "0" }),
    el("p", { class: "job-message small" }),
    el("div", { class: "study-charts" },
      el("figure", { class: "study-heat" }, el("figcaption", {}, "BC-MSE by augmentation pair"), el("div", { class: "chart-box" })),
      el("figure", { class: "study-fractions" }, el("figcaption", {}, "BC-MSE by training data"), el("div", { class: "chart-box" }),
        el("div", { class: "legend-box" }))),
    el("p", { class: "study-msg small muted" }));
}

function drawStudy(st: Study, runs: StudyRun[]): void {
  const s = summarise(runs), card = st.card;
  card.dataset.runs = String(s.done);
  const [heatBox, curveBox] = [...card.querySelectorAll<HTMLElement>(".chart-box")];
  const legendBox = card.querySelector<HTMLElement>(".legend-box")!;
  const charts = card.querySelector<HTMLElement>(".study-charts")!;
  charts.hidden = !s.done;
  if (s.done) {
    heatBox.replaceChildren(heatmap(s, String(st.job.id)) as unknown as Node);
    const { chart, legend } = fractionCurve(s);
    curveBox.replaceChildren(chart as unknown as Node);
    legendBox.replaceChildren(legend);
  }
  const split = runs.find((r) => r.split)?.split;
  card.querySelector(".study-msg")!.textContent = s.done
    ? `${s.done} run${s.done === 1 ? "" : "s"} scored${split ? ` on the ${split} split` : ""}`
      + (s.skipped.length ? ` · ${s.skipped.length} skipped (a data fraction too small for the dataset): ${s.skipped.join(", ")}` : "")
    : st.job.status === "queued" || st.job.status === "running" ? "No run finished yet." : "No run was scored.";
}

function updateStudy(st: Study): void {
  const { job, card } = st;
  showJobState(card, job);
  const msg = card.querySelector<HTMLElement>(".job-message")!;
  msg.className = `job-message small${job.status === "failed" ? " bad" : ""}`;
  msg.textContent = job.status === "failed" ? `Failed: ${job.error ?? job.message}`
    : job.status === "succeeded" ? `Finished ${fmtDate(job.finished_at)}` : job.message || job.status;
}

async function pollStudies(): Promise<void> {
  const page = await api<{ items: Job[]; total: number }>("/jobs?kind=policy_study&limit=4");
  for (const job of page.items) {
    let st = studies.get(job.id);
    if (!st) { st = { job, card: studyCard(job), runs: -1, fetchedFinal: false }; studies.set(job.id, st); }
    st.job = job;
    updateStudy(st);
    if (!st.fetchedFinal && job.status !== "queued") {
      try {
        const got = await api<{ runs: StudyRun[] }>(`/jobs/${job.id}/study`);
        if (got.runs.length !== st.runs || FINISHED.has(job.status)) { st.runs = got.runs.length; drawStudy(st, got.runs); }
        st.fetchedFinal = FINISHED.has(job.status);
      } catch { /* next tick */ }
    } else if (st.runs < 0) { st.runs = 0; drawStudy(st, []); }
  }
  const box = $("studies"), order = page.items.map((j) => studies.get(j.id)!.card);
  if (order.some((c, i) => box.children[i] !== c) || box.children.length !== order.length) box.replaceChildren(...order);
  $("studies-note").textContent = page.total ? `${page.total} stud${page.total === 1 ? "y" : "ies"}; the newest shown.`
    : "No study yet.";
}

// --- the registry -------------------------------------------------------------------------------

const STATUS_CLASS: Record<string, string> = { trained: "", accepted: "accepted", rejected: "rejected" };

function metricCell(m: Record<string, unknown>, key: string, digits = 3): HTMLElement {
  const v = metric(m, key);
  return el("td", {}, v ? fmtNum(v.value, digits) : "—");
}

function policyRow(p: Policy): HTMLElement {
  const m = p.metrics ?? {}, bc = metric(m, "bc_mse"), rnd = metric(m.random as Record<string, unknown>, "bc_mse");
  const actions = el("td", { class: "actions" });
  if (p.status !== "accepted") {
    const b = el("button", { type: "button", class: "accept small-btn" }, "Accept");
    b.addEventListener("click", (e) => { e.stopPropagation(); verdict(p.version, "accept"); });
    actions.append(b);
  }
  if (p.status !== "rejected") {
    const b = el("button", { type: "button", class: "discard small-btn" }, "Reject");
    b.addEventListener("click", (e) => { e.stopPropagation(); verdict(p.version, "reject"); });
    actions.append(b);
  }
  const ratio = bc && rnd && bc.value > 0 ? ` (${(rnd.value / bc.value).toFixed(1)}× worse)` : "";
  const tr = el("tr", { "data-policy": String(p.version), "data-status": p.status, tabindex: "0",
    class: [p.version === selected ? "selected" : "", p.in_use ? "in-use" : ""].join(" ") },
    el("td", {}, `v${p.version}`),
    el("td", {}, el("span", { class: `badge ${STATUS_CLASS[p.status]}` }, p.status), p.in_use ? el("span", { class: "badge in-use" }, "in use") : ""),
    el("td", {}, p.task), el("td", {}, p.model), el("td", {}, p.dataset_id != null ? el("a", { href: `/datasets.html?id=${p.dataset_id}` }, dsName(p.dataset_id)) : "—"),
    el("td", { class: "bc" }, bc ? fmtNum(bc.value) : "—", bc?.ci95 ? el("span", { class: "muted small" }, ` [${fmtNum(bc.ci95[0], 3)}, ${fmtNum(bc.ci95[1], 3)}]`) : ""),
    el("td", {}, rnd ? fmtNum(rnd.value) : "—", el("span", { class: "muted small" }, ratio)),
    metricCell(m, "direction_error_deg"), metricCell(m, "rotation_error_deg"), metricCell(m, "gripper_accuracy"),
    metric(m, "gripper_f1") ? metricCell(m, "gripper_f1") : metricCell(m, "f1"),
    el("td", {}, fmtDate(p.created_at)), actions);
  tr.addEventListener("click", () => select(p.version));
  tr.addEventListener("keydown", (e) => { if (e.key === "Enter" && e.target === tr) select(p.version); });
  return tr;
}

async function verdict(version: number, kind: "accept" | "reject"): Promise<void> {
  const msg = $("policy-msg");
  try {
    const p = await api<Policy>(`/policies/${version}/${kind}`, { method: "POST" });
    msg.className = "ok";
    msg.textContent = kind === "accept" ? `Policy v${version} accepted${p.in_use ? `: now in use for ${p.task}` : ""}.`
      : `Policy v${version} rejected.`;
  } catch (e) {
    msg.className = "bad";
    msg.textContent = e instanceof ApiError && e.status === 409 ? `Unchanged: ${e.message}` : (e as Error).message;
  }
  await loadPolicies();
}

async function loadPolicies(): Promise<void> {
  policies = await api<Policy[]>("/policies");
  if (selected == null && policies.length) selected = policies[0].version;
  $("policies").querySelector("tbody")!.replaceChildren(...(policies.length ? policies.map(policyRow)
    : [el("tr", {}, el("td", { colspan: "13" }, "No policies yet: a finished training run registers one."))]));
  const p = policies.find((x) => x.version === selected);
  if (p && shown !== p.version) await showPolicy(p);
  else if (p) showMeta(p);
}

function select(version: number): void {
  selected = version;
  history.replaceState(null, "", `?version=${version}`);
  for (const tr of document.querySelectorAll<HTMLElement>("#policies tr[data-policy]"))
    tr.classList.toggle("selected", tr.dataset.policy === String(version));
  const p = policies.find((x) => x.version === version);
  if (p) showPolicy(p).then(() => $("detail").scrollIntoView({ behavior: "smooth", block: "start" }));
}

// --- one policy ---------------------------------------------------------------------------------

let shown: number | null = null;
let curves: Curves | null = null;
let pred: Predictions | null = null;
let cursor = 0;
let playing: number | null = null;
let unit = 1;
const frames = new Map<number, HTMLImageElement>();

function showMeta(p: Policy): void {
  const c = p.config ?? {};
  // the checkpoint's config (policy/train.py): the run's settings under "training", the input under "preprocess"
  const t = (c.training ?? {}) as Record<string, unknown>, pre = (c.preprocess ?? {}) as Record<string, unknown>;
  const augs = Array.isArray(c.augmentations) ? (c.augmentations.length ? c.augmentations.join(", ") : "none") : "—";
  const history = Number(pre.history ?? 1);
  const mixture = Number(((c.model_params ?? {}) as Record<string, unknown>).mixture ?? 1);
  $("detail-title").textContent = `Policy v${p.version} · ${p.model} · ${p.task}`;
  $("detail-meta").textContent = [p.status + (p.in_use ? " (in use)" : ""), p.dataset_id != null ? dsName(p.dataset_id) : "",
    `augmentations: ${augs}`, pre.crop != null ? `input ${pre.crop} px` : "", history > 1 ? `sees ${history} steps' frames` : "",
    mixture > 1 ? `translation: a mixture of ${mixture} Gaussians` : "", t.steps != null ? `${t.steps} steps` : "", t.batch_size != null ? `batch ${t.batch_size}` : "",
    t.lr != null ? `lr ${t.lr}` : "", t.seed != null ? `seed ${t.seed}` : "", p.job_id != null ? `job #${p.job_id}` : "",
    p.archive_sha256 ? `archive sha256 ${p.archive_sha256.slice(0, 12)}…` : ""].filter(Boolean).join(" · ");
}

function metricsTable(m: Record<string, unknown>): HTMLElement[] {
  const rand = (m.random ?? {}) as Record<string, unknown>;
  const keys = [...Object.keys(METRIC_NAMES).filter((k) => metric(m, k)),
    ...Object.keys(m).filter((k) => !(k in METRIC_NAMES) && k !== "random" && typeof m[k] === "object" && metric(m, k))];
  const ci = (v: { ci95?: [number, number] } | null) => (v?.ci95 ? `[${fmtNum(v.ci95[0], 3)}, ${fmtNum(v.ci95[1], 3)}]` : "—");
  const rows = keys.map((k) => {
    const v = metric(m, k), r = metric(rand, k);
    return el("tr", { "data-metric": k }, el("th", {}, METRIC_NAMES[k] ?? k.replace(/_/g, " ")), el("td", {}, fmtNum(v?.value)),
      el("td", { class: "muted" }, ci(v)), el("td", {}, r ? fmtNum(r.value) : "—"));
  });
  const train = m.train as Record<string, unknown> | undefined, tbc = metric(train, "bc_mse");
  const foot = [`${m.split ?? "held-out"} split: ${m.episodes ?? "?"} episodes, ${m.steps ?? "?"} steps`,
    m.labels ? `labels: ${m.labels}` : "", tbc ? `training-split BC-MSE ${fmtNum(tbc.value)}` : "",
    typeof m.random_over_model_bc_mse === "number" ? `random ÷ policy BC-MSE = ${m.random_over_model_bc_mse.toFixed(1)}×` : ""]
    .filter(Boolean).join(" · ");
  return [el("thead", {}, el("tr", {}, el("th", {}, "metric"), el("th", {}, "policy"), el("th", {}, "95 % CI"), el("th", {}, "random"))),
    el("tbody", {}, ...(rows.length ? rows : [el("tr", {}, el("td", { colspan: "4" }, "No metrics recorded."))])),
    el("caption", {}, foot)];
}

async function showPolicy(p: Policy): Promise<void> {
  shown = p.version;
  $("detail").hidden = false;
  $("detail").dataset.policy = String(p.version);
  showMeta(p);
  $("metrics").replaceChildren(...metricsTable(p.metrics ?? {}));
  curves = null; pred = null; frames.clear(); cursor = 0;
  drawPolicy();
  const [c, pr] = await Promise.allSettled([api<Curves>(`/policies/${p.version}/curves`), api<Predictions>(`/policies/${p.version}/predictions`)]);
  if (shown !== p.version) return;
  curves = c.status === "fulfilled" ? c.value : { train: [], val: [] };
  $("pred-error").textContent = "";
  if (pr.status === "fulfilled" && pr.value.frames.length) {
    pred = pr.value;
    const all = [...pred.recorded, ...pred.predicted].map((a) => Math.hypot(a[0], a[1]));
    unit = Math.max(1e-6, ...all);
    const s = $<HTMLInputElement>("pred-scrub");
    s.max = String(pred.frames.length - 1); s.value = "0";
    $("pred-episode").textContent = `(${pred.episode}, ${pred.frames.length} frames)`;
  } else {
    $("pred-error").textContent = pr.status === "rejected" ? (pr.reason as Error).message : "No held-out frames.";
  }
  drawPolicy();
}

function frameImage(k: number): HTMLImageElement | null {
  if (!pred) return null;
  let img = frames.get(k);
  if (!img) {
    img = new Image();
    img.onload = () => { if (k === cursor) drawFrame(); };
    img.src = pred.frames[k];
    frames.set(k, img);
  }
  return img;
}

function drawFrame(): void {
  const c = $<HTMLCanvasElement>("pred-frame"), { w, h, ctx } = fitCanvas(c, 1);
  ctx.fillStyle = "#222"; ctx.fillRect(0, 0, w, h);
  if (!pred) {
    ctx.fillStyle = "#ccc"; ctx.font = "14px system-ui, sans-serif"; ctx.textAlign = "center";
    ctx.fillText($("pred-error").textContent ? "no held-out predictions" : "loading…", w / 2, h / 2);
    return;
  }
  const img = frameImage(cursor)!;
  if (img.complete && img.naturalWidth) ctx.drawImage(img, 0, 0, w, h);
  const rec = pred.recorded[cursor], pr = pred.predicted[cursor];
  drawTranslation(ctx, w, h, rec, COLOURS.recArrow, unit);
  drawTranslation(ctx, w, h, pr, COLOURS.predArrow, unit);
  const x = 6 + chip(ctx, `recorded: ${gripperWord(rec[9])}`, 6, 6, "#00707c", 13) + 6;
  chip(ctx, `predicted: ${gripperWord(pr[9])}`, x, 6, "#a3154f", 13);
  c.dataset.frame = String(cursor);
  for (const k of [cursor + 1, cursor + 2]) if (k < pred.frames.length) frameImage(k);
  $("pred-info").textContent = `frame ${cursor + 1}/${pred.frames.length} · recorded Δ ${signed(rec[0])}, ${signed(rec[1])}, ${signed(rec[2])}`
    + ` · predicted ${signed(pr[0])}, ${signed(pr[1])}, ${signed(pr[2])}`;
}

const AXES = [["plot-dx", "Δx (right)"], ["plot-dy", "Δy (down)"], ["plot-dz", "Δz (forward)"]] as const;
const predFrames = new Map<string, PlotFrame>();

function drawPredPlots(): void {
  AXES.forEach(([id, label], k) => {
    const pts = (rows: number[][] | undefined) => (rows ?? []).map((a, i) => [i, a[k]] as [number, number]);
    predFrames.set(id, linePlot($<HTMLCanvasElement>(id), [
      { name: "recorded", colour: COLOURS.rec, points: pts(pred?.recorded), width: 2 },
      { name: "predicted", colour: COLOURS.pred, points: pts(pred?.predicted), dash: [5, 3], width: 2 }],
    { xLabel: "frame", yLabel: label, cursor: pred ? cursor : null, yZero: true, xMin: 0, legend: false, xInteger: true,
      xMax: pred ? Math.max(1, pred.frames.length - 1) : 1, empty: "no held-out predictions" }));
  });
}

function drawPolicy(): void {
  drawCurves($<HTMLCanvasElement>("policy-curves"), curves);
  drawFrame();
  drawPredPlots();
}

function seek(k: number): void {
  if (!pred) return;
  cursor = Math.max(0, Math.min(pred.frames.length - 1, Math.round(k)));
  $<HTMLInputElement>("pred-scrub").value = String(cursor);
  drawFrame();
  drawPredPlots();
}

function togglePlay(): void {
  if (playing != null) { clearInterval(playing); playing = null; $("pred-play").textContent = "▶"; return; }
  if (!pred) return;
  if (cursor >= pred.frames.length - 1) seek(0);
  $("pred-play").textContent = "❚❚";
  playing = window.setInterval(() => { if (!pred || cursor >= pred.frames.length - 1) togglePlay(); else seek(cursor + 1); }, 120);
}

// --- start --------------------------------------------------------------------------------------

async function main(): Promise<void> {
  const me = await currentUser();
  if (!me) { location.href = "/?next=" + encodeURIComponent(location.pathname + location.search); return; }
  $("who").textContent = `${me.username} (${me.role})`;
  const s = $<HTMLInputElement>("pred-scrub");
  s.addEventListener("input", () => seek(Number(s.value)));
  $("pred-play").addEventListener("click", togglePlay);
  for (const [id] of AXES) {
    const c = $<HTMLCanvasElement>(id);
    c.addEventListener("click", (e) => {
      const f = predFrames.get(id);
      if (pred && f) seek(f.xAt(e.clientX));
    });
  }
  document.addEventListener("keydown", (e) => {
    const t = e.target as HTMLElement;
    if (t instanceof HTMLInputElement || t instanceof HTMLSelectElement || t instanceof HTMLTextAreaElement) return;
    if (e.key === "ArrowRight") { e.preventDefault(); seek(cursor + 1); }
    if (e.key === "ArrowLeft") { e.preventDefault(); seek(cursor - 1); }
  });
  let resized = 0;
  window.addEventListener("resize", () => {
    clearTimeout(resized);
    resized = window.setTimeout(() => { drawPolicy(); for (const r of runs.values()) updateCard(r); }, 150);
  });
  try {
    for (const d of await api<Dataset[]>("/datasets")) datasetVersion.set(d.id, d.version);
  } catch { /* the pages still work with ids */ }
  try {
    await Promise.all([pollRuns(), loadPolicies(), pollStudies()]);
  } catch (e) {
    $("policy-msg").className = "bad"; $("policy-msg").textContent = (e as Error).message;
  }
  if (focusJob) runs.get(focusJob)?.card.scrollIntoView({ block: "center" });
  window.setInterval(() => { if (!document.hidden) pollRuns().catch(() => null); }, 2500);
  window.setInterval(() => { if (!document.hidden) pollStudies().catch(() => null); }, STUDY_POLL_MS);
}

main();
