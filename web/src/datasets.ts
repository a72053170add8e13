// The datasets page (admins): freeze accepted demos into a versioned snapshot, follow its build,
// look at what it holds (counts, sample frames with their actions drawn), download it, and launch a
// training run on it.
import { api, ApiError, currentUser, Demo, el, Page } from "./lib/api";
import {
  $, chip, Count, Dataset, drawTranslation, FINISHED, fitCanvas, fmtBytes, fmtDate, gripperWord, Job, loadImage,
  Sample, signed,
} from "./lib/ml";

// The paper's best augmentations per task (core/training.py's PAPER_BEST_AUGMENTATIONS).
const PAPER_BEST: Record<string, string[]> = { push: ["crop", "jitter"], stack: ["rotate", "jitter"] };
let datasets: Dataset[] = [];
let selected: number | null = Number(new URLSearchParams(location.search).get("id")) || null;
const jobs = new Map<number, Job>();
let shownDetail = "";  // the dataset id and status the detail panel was drawn for
let formFor: number | null = null;  // the dataset the training form was last reset for
let drawn: { c: HTMLCanvasElement; s: Sample }[] = [];  // the samples on show, redrawn when the window resizes
let unit = 0.05;  // their common arrow scale

const names = (v: FormDataEntryValue | null) => String(v ?? "").split(",").map((s) => s.trim()).filter(Boolean);

function nextDay(date: string): string {
  const d = new Date(date + "T00:00:00Z");
  d.setUTCDate(d.getUTCDate() + 1);
  return d.toISOString().slice(0, 10);
}

function createBody(f: FormData): Record<string, unknown> {
  const num = (k: string) => Number(f.get(k));
  const selection: Record<string, unknown> = {
    task: f.get("task"), scenes: names(f.get("scenes")), objects: names(f.get("objects")), devices: names(f.get("devices")),
  };
  if (f.get("since")) selection.since = String(f.get("since"));
  if (f.get("until")) selection.until = nextDay(String(f.get("until")));  // the API's "until" is exclusive
  return {
    name: String(f.get("name") ?? "").trim(), selection,
    splits: {
      test_scenes: names(f.get("test_scenes")), test_objects: names(f.get("test_objects")),
      test_fraction: num("test_fraction"), val_fraction: num("val_fraction"), seed: num("seed"),
      missing_gripper: f.get("missing_gripper"),
    },
  };
}

async function create(ev: SubmitEvent): Promise<void> {
  ev.preventDefault();
  const form = ev.target as HTMLFormElement, btn = $<HTMLButtonElement>("create-send");
  $("create-error").textContent = "";
  btn.disabled = true;
  try {
    const ds = await api<Dataset>("/datasets", { method: "POST", body: JSON.stringify(createBody(new FormData(form))) });
    selected = ds.id;
    await loadList();
  } catch (e) {
    $("create-error").textContent = e instanceof ApiError && e.status === 422 ? `Not built: ${e.message}` : String((e as Error).message);
  } finally {
    btn.disabled = false;
  }
}

function statusCell(d: Dataset): HTMLElement {
  const td = el("td", {}, el("span", { class: `badge ${d.status}` }, d.status));
  const job = d.job_id != null ? jobs.get(d.job_id) : undefined;
  if (d.status === "building") {
    const p = el("progress", { max: "1", value: String(job?.progress ?? 0) });
    td.append(p, el("div", { class: "muted small" }, job ? (job.message || job.status) : "queued"));
  }
  if (d.status === "failed" && d.error) td.append(el("div", { class: "bad small" }, d.error));
  return td;
}

function renderList(): void {
  const rows = datasets.map((d) => {
    const tr = el("tr", { "data-dataset": String(d.id), "data-status": d.status, tabindex: "0", class: d.id === selected ? "selected" : "" },
      el("td", {}, `v${d.version}`), el("td", {}, d.name || "—"), el("td", {}, d.task), statusCell(d),
      el("td", {}, d.counts.episodes != null ? String(d.counts.episodes) : d.counts.demos != null ? `${d.counts.demos} demos` : "—"),
      el("td", {}, d.counts.steps != null ? String(d.counts.steps) : "—"),
      el("td", { title: d.content_hash ?? "" }, d.content_hash ? el("code", {}, d.content_hash.slice(0, 12)) : "—"),
      el("td", {}, fmtBytes(d.size_bytes)), el("td", {}, fmtDate(d.created_at)));
    const pick = () => { selected = d.id; history.replaceState(null, "", `?id=${d.id}`); renderList(); renderDetail(); };
    tr.addEventListener("click", pick);
    tr.addEventListener("keydown", (e) => { if (e.key === "Enter") pick(); });
    return tr;
  });
  $("datasets").querySelector("tbody")!.replaceChildren(...(rows.length ? rows
    : [el("tr", {}, el("td", { colspan: "9" }, "No datasets yet: build one with the form."))]));
}

async function loadList(): Promise<void> {
  datasets = await api<Dataset[]>("/datasets");
  if (selected == null && datasets.length) selected = datasets[0].id;
  if (selected != null) history.replaceState(null, "", `?id=${selected}`);
  renderList();
  await renderDetail();
}

// While a dataset builds, follow its job; reload the list when it finishes.
async function poll(): Promise<void> {
  const building = datasets.filter((d) => d.status === "building" && d.job_id != null);
  if (!building.length || document.hidden) return;
  let finished = false;
  for (const d of building) {
    try {
      const j = await api<Job>(`/jobs/${d.job_id}`);
      jobs.set(j.id, j);
      finished ||= FINISHED.has(j.status);
    } catch { /* the next tick tries again */ }
  }
  if (finished) await loadList(); else renderList();
}

function countTable(title: string, counts: Record<string, Count> | undefined): HTMLElement {
  const rows = Object.entries(counts ?? {});
  return el("table", { class: "ml-table counts-table", "data-counts": title },
    el("thead", {}, el("tr", {}, el("th", {}, title), el("th", {}, "episodes"), el("th", {}, "steps"))),
    el("tbody", {}, ...(rows.length ? rows.map(([k, c]) => el("tr", {}, el("td", {}, k), el("td", {}, String(c.episodes)),
      el("td", {}, String(c.steps)))) : [el("tr", {}, el("td", { colspan: "3" }, "—"))])));
}

async function drawSample(c: HTMLCanvasElement, s: Sample, unit: number): Promise<void> {
  const img = await loadImage(s.image);
  const { w, h, ctx } = fitCanvas(c, 1);
  ctx.fillStyle = "#222"; ctx.fillRect(0, 0, w, h);
  if (img) ctx.drawImage(img, 0, 0, w, h);
  drawTranslation(ctx, w, h, s.action, "#00e5ff", unit);
  const g = s.action[9];
  chip(ctx, gripperWord(g), 6, 6, g >= 0.5 ? "#c62828" : "#2e7d32", 13);
  c.dataset.drawn = img ? "1" : "no-image";
}

function describeSample(s: Sample): string {
  const [dx, dy, dz] = s.action;
  return `${s.split} · ${s.scene || "no scene"}${s.objects.length ? " · " + s.objects.join(", ") : ""} · frame ${s.frame}`
    + ` · Δ ${signed(dx)}, ${signed(dy)}, ${signed(dz)}`;
}

async function renderDetail(): Promise<void> {
  const d = datasets.find((x) => x.id === selected);
  const box = $("detail");
  if (!d) { box.hidden = true; shownDetail = ""; return; }
  const key = `${d.id}:${d.status}`;
  if (key === shownDetail) return;
  shownDetail = key;
  box.hidden = false;
  box.dataset.dataset = String(d.id);
  $("detail-title").textContent = `Dataset v${d.version}${d.name ? ` · ${d.name}` : ""} (${d.task})`;
  const sp = d.splits as Record<string, unknown>, list = (v: unknown) => (Array.isArray(v) && v.length ? v.join(", ") : "none");
  $("detail-meta").textContent = [`held-out scenes: ${list(sp.test_scenes)}`, `held-out objects: ${list(sp.test_objects)}`,
    `test fraction ${sp.test_fraction ?? 0}`, `validation fraction ${sp.val_fraction ?? 0}`, `seed ${sp.seed ?? 0}`,
    `missing gripper: ${sp.missing_gripper ?? "refuse"}`, d.content_hash ? `sha256 ${d.content_hash}` : ""].filter(Boolean).join(" · ");
  const ready = d.status === "ready";
  for (const id of ["download", "train"]) $(id).hidden = !ready;
  $<HTMLAnchorElement>("download").href = `/api/datasets/${d.id}/download`;
  $("counts").replaceChildren(...(ready
    ? [countTable("split", d.counts.by_split), countTable("scene", d.counts.by_scene), countTable("object", d.counts.by_object)]
    : [el("p", { class: d.status === "failed" ? "bad" : "muted" },
      d.status === "failed" ? `The build failed: ${d.error ?? "no reason given"}` : "Building: counts and samples appear when it is ready.")]));
  $("samples").replaceChildren();
  drawn = [];
  // a newly chosen dataset resets the training form: the paper's best augmentations for its task, as a
  // starting point, and no earlier answer; the same dataset turning ready keeps what the admin did there
  if (formFor !== d.id) {
    formFor = d.id;
    for (const cb of document.querySelectorAll<HTMLInputElement>("#train input[name=aug]"))
      cb.checked = (PAPER_BEST[d.task] ?? []).includes(cb.value);
    $("train-status").textContent = "";
  }
  if (!ready) return;
  try {
    const r = await api<{ samples: Sample[] }>(`/datasets/${d.id}/samples?n=6`);
    const figs = r.samples.map((s) => {
      const c = el("canvas", { class: "sample", "aria-label": describeSample(s) });
      const fig = el("figure", { "data-episode": s.episode }, c, el("figcaption", {}, describeSample(s)));
      return { fig, c, s };
    });
    $("samples").replaceChildren(...figs.map((f) => f.fig));
    // one scale for all: the largest image-plane step shown is drawn at 40 % of the frame
    unit = Math.max(0.05, ...r.samples.map((s) => Math.hypot(s.action[0], s.action[1])));
    drawn = figs;
    await Promise.all(figs.map((f) => drawSample(f.c, f.s, unit)));
  } catch (e) {
    $("samples").replaceChildren(el("p", { class: "bad" }, `No samples: ${(e as Error).message}`));
  }
}

// IDLE_STEP: the normalised step below which a step counts as idle (bench/study.py's arms use it too)
const IDLE_STEP = 0.05;

// the form's input choices as train_policy parameters (core/training.py: preprocess, min_step_norm, idle_steps,
// model_params' mixture); the defaults are left out, so a job that keeps them reads as before these choices existed
function inputParams(f: FormData): Record<string, unknown> {
  const [size, crop] = String(f.get("input") ?? "240/224").split("/").map(Number);
  const history = Number(f.get("history") ?? 1), idle = String(f.get("idle") ?? "keep");
  const mixture = Number(f.get("mixture") ?? 1);
  const out: Record<string, unknown> = {};
  if (history > 1 || size !== 240 || crop !== 224) out.preprocess = { size, crop, ...(history > 1 ? { history } : {}) };
  if (idle !== "keep") Object.assign(out, { min_step_norm: IDLE_STEP, idle_steps: idle });
  if (mixture > 1) out.model_params = { mixture };
  return out;
}

async function train(ev: SubmitEvent): Promise<void> {
  ev.preventDefault();
  const d = datasets.find((x) => x.id === selected);
  if (!d) return;
  const f = new FormData(ev.target as HTMLFormElement), num = (k: string) => Number(f.get(k));
  const params = {
    dataset_id: d.id, model: f.get("model"), augmentations: f.getAll("aug").map(String),
    steps: num("steps"), batch_size: num("batch_size"), lr: num("lr"), seed: num("seed"), fraction: num("fraction"),
    checkpoint_every: num("checkpoint_every"), eval_every: num("eval_every"),
    ...inputParams(f),
  };
  const status = $("train-status"), btn = $<HTMLButtonElement>("train-send");
  btn.disabled = true;
  try {
    const job = await api<Job>("/jobs", { method: "POST", body: JSON.stringify({ kind: "train_policy", params }) });
    status.className = "span ok";
    status.replaceChildren(`Training job #${job.id} queued on the ${job.queue} queue. `,
      el("a", { href: `/policies.html?job=${job.id}`, id: "train-follow" }, "Follow it on the policies page →"));
  } catch (e) {
    status.className = "span bad";
    status.textContent = e instanceof ApiError && e.status === 422 ? `Not started: ${e.message}` : (e as Error).message;
  } finally {
    btn.disabled = false;
  }
}

// Names of scenes and objects among the accepted demos, offered as suggestions.
async function suggestions(): Promise<void> {
  try {
    const page = await api<Page<Demo & { objects: string[] }>>("/demos?status=accepted&limit=500");
    const scenes = new Map<string, number>(), objects = new Map<string, number>();
    for (const d of page.items) {
      if (d.scene) scenes.set(d.scene, (scenes.get(d.scene) ?? 0) + 1);
      for (const o of d.objects ?? []) objects.set(String(o), (objects.get(String(o)) ?? 0) + 1);
    }
    $("known-scenes").replaceChildren(...[...scenes.keys()].sort().map((s) => el("option", { value: s })));
    $("known-objects").replaceChildren(...[...objects.keys()].sort().map((s) => el("option", { value: s })));
    const fmt = (m: Map<string, number>) => [...m].sort().map(([k, n]) => `${k} (${n})`).join(", ") || "none";
    $("known").textContent = `${page.total} accepted demos · scenes: ${fmt(scenes)} · objects: ${fmt(objects)}`;
  } catch { /* suggestions are a convenience */ }
}

async function main(): Promise<void> {
  const me = await currentUser();
  if (!me) { location.href = "/?next=" + encodeURIComponent(location.pathname + location.search); return; }
  $("who").textContent = `${me.username} (${me.role})`;
  $<HTMLFormElement>("create").addEventListener("submit", create);
  $<HTMLFormElement>("train").addEventListener("submit", train);
  let resized = 0;
  window.addEventListener("resize", () => {
    clearTimeout(resized);
    // only the canvases follow the window: the form and its last answer stay as they are
    resized = window.setTimeout(() => { for (const f of drawn) drawSample(f.c, f.s, unit).catch(() => null); }, 200);
  });
  suggestions();
  try {
    await loadList();
  } catch (e) {
    $("list-error").textContent = (e as Error).message;
  }
  window.setInterval(() => { poll().catch(() => null); }, 1500);
}

main();
