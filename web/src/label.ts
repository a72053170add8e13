// Labelling fingertips: click the two tips on full-resolution frames, set their visibility and the
// gripper state, save; zoom at the cursor and pan; the queue serves the frames worth labelling next
// (the detector's least confident ones, pre-filled, once a detector is accepted).
import { api, ApiError, currentUser, problemText } from "./lib/api";
import {
  DemoFrames, Edit, FrameInfo, LabelSummary, NextFrame, NextFrames, Tip, Visibility, VISIBILITIES,
  cloneEdit, editFromFrame, sameEdit,
} from "./lib/label-types";
import { helpButton, installKeyHelp, KEYS, LABEL_KEYS, SHARED_KEYS } from "./lib/keys";

// what the API asks before it trains a detector (core/coco.py MIN_TRAIN_LABELS, server/labels.py)
const MIN_TRAIN_LABELS = 8;

const $ = (id: string) => document.getElementById(id)!;
const canvas = $("stage") as HTMLCanvasElement;
const ctx = canvas.getContext("2d")!;

let demo: DemoFrames | null = null;
let frame = 0;
let img: HTMLImageElement | null = null;
let edit: Edit = { tips: [null, null], gripper: null };
let saved: Edit = cloneEdit(edit);
let history: Edit[] = [];
let active = 0; // the tip the next click places
let queue: NextFrame[] = [];
let saves = 0; // saves made on this page: tells the next status line to confirm the last one
let lastSaved = "";
let training = false;
// view: screen = offset + scale · image
let scale = 1, ox = 0, oy = 0;
let spaceDown = false;
let demoStale = false; // the detector in use changed: predictions must be fetched again

function status(msg: string, bad = false): void {
  const s = $("status");
  s.textContent = msg;
  s.className = bad ? "bad" : "muted";
}

function current(): FrameInfo | null { return demo ? demo.frames[frame] ?? null : null; }
function dirty(): boolean { return !sameEdit(edit, saved); }
function complete(): boolean {
  return edit.tips.every((t) => t !== null);
}

function push(): void {
  history.push(cloneEdit(edit));
  if (history.length > 200) history.shift();
}

// ---- drawing ---------------------------------------------------------------------------------

function fit(): void {
  if (!img) return;
  const r = canvas.getBoundingClientRect();
  scale = Math.min(r.width / img.naturalWidth, r.height / img.naturalHeight);
  ox = (r.width - img.naturalWidth * scale) / 2;
  oy = (r.height - img.naturalHeight * scale) / 2;
}

function resize(): void {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.round(r.width * dpr);
  canvas.height = Math.round(r.height * dpr);
  draw();
}

// A label's pixel (u, v) has its centre at image coordinate (u + 0.5, v + 0.5).
function toScreen(u: number, v: number): [number, number] { return [ox + (u + 0.5) * scale, oy + (v + 0.5) * scale]; }
function toImage(x: number, y: number): [number, number] { return [(x - ox) / scale - 0.5, (y - oy) / scale - 0.5]; }

function draw(): void {
  const dpr = window.devicePixelRatio || 1;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#20252a";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (!img) return;
  ctx.setTransform(dpr * scale, 0, 0, dpr * scale, dpr * ox, dpr * oy);
  ctx.imageSmoothingEnabled = scale < 3; // crisp pixels when zoomed in
  ctx.drawImage(img, 0, 0);
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const placed = edit.tips.map((t) => (t && t.visibility !== "out_of_frame" ? toScreen(t.u, t.v) : null));
  if (placed[0] && placed[1]) {
    ctx.strokeStyle = edit.gripper === 1 ? "#ff9f1c" : "#2ec4b6";
    ctx.lineWidth = 2;
    ctx.setLineDash(edit.fromPrediction ? [6, 4] : []);
    ctx.beginPath();
    ctx.moveTo(...placed[0]);
    ctx.lineTo(...placed[1]);
    ctx.stroke();
    ctx.setLineDash([]);
  }
  placed.forEach((p, k) => {
    if (!p) return;
    const t = edit.tips[k]!;
    ctx.beginPath();
    ctx.arc(p[0], p[1], 7, 0, Math.PI * 2);
    ctx.lineWidth = k === active ? 3 : 2;
    ctx.strokeStyle = k === 0 ? "#4cc9f0" : "#f72585";
    ctx.setLineDash(t.visibility === "occluded" || edit.fromPrediction ? [3, 3] : []);
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.beginPath(); // crosshair at the exact point
    ctx.moveTo(p[0] - 3, p[1]); ctx.lineTo(p[0] + 3, p[1]);
    ctx.moveTo(p[0], p[1] - 3); ctx.lineTo(p[0], p[1] + 3);
    ctx.lineWidth = 1;
    ctx.stroke();
    ctx.font = "bold 13px system-ui, sans-serif";
    ctx.fillStyle = ctx.strokeStyle;
    ctx.fillText(k === 0 ? "L" : "R", p[0] + 9, p[1] - 9);
  });
}

function render(): void {
  draw();
  const f = current();
  for (const k of [0, 1]) {
    const t = edit.tips[k];
    $(`coord-${k}`).textContent = !t ? "not placed" : t.visibility === "out_of_frame" ? "out of frame"
      : `${t.u.toFixed(1)}, ${t.v.toFixed(1)}`;
    document.querySelectorAll<HTMLButtonElement>(`fieldset.tip[data-tip="${k}"] [data-vis]`).forEach((b) => {
      b.setAttribute("aria-pressed", String(!!t && t.visibility === b.dataset.vis));
    });
    document.querySelector(`fieldset.tip[data-tip="${k}"]`)!.classList.toggle("active", k === active);
  }
  document.querySelectorAll<HTMLButtonElement>("#gripper [data-g]").forEach((b) => {
    b.setAttribute("aria-pressed", String((edit.gripper === null ? "" : String(edit.gripper)) === b.dataset.g));
  });
  $("gripper-note").textContent = edit.gripper === null ? "not set (saved as unknown)" : "";
  $("hint").textContent = !edit.tips[active] ? `Click the ${active === 0 ? "left" : "right"} fingertip`
    : edit.fromPrediction ? "The detector's guess: correct it, then S saves (Enter: save and next)"
      : complete() ? (dirty() || !f?.label ? "Unsaved: S saves, Enter saves and moves on" : "Saved") : "";
  if (demo && f) {
    $("where").textContent = `Demo ${demo.demo_id} · ${demo.task} · ${demo.scene || "no scene"} · frame ${frame + 1} of ${demo.frames.length} (${f.name})`;
    $("origin").textContent = f.label
      ? `Labelled by ${f.label.labelled_by ?? "?"} ${new Date(f.label.updated_at).toLocaleString()}${f.label.source === "import" ? " (imported)" : ""}`
      : edit.fromPrediction && f.prediction
        ? `Pre-filled by detector v${f.prediction.model_version ?? "?"} (confidence ${f.prediction.confidence.toFixed(2)}): correct it and save`
        : "Not labelled yet";
  }
  ($("delete") as HTMLButtonElement).disabled = !f?.label;
  ($("undo") as HTMLButtonElement).disabled = history.length === 0;
  ($("prev") as HTMLButtonElement).disabled = !demo || frame === 0;
  ($("next") as HTMLButtonElement).disabled = !demo || frame >= demo.frames.length - 1;
}

// ---- loading ---------------------------------------------------------------------------------

async function refreshSummary(): Promise<void> {
  const s = await api<LabelSummary>("/labels/summary");
  const bar = $("goal-bar") as HTMLProgressElement;
  bar.max = s.goal;
  bar.value = Math.min(s.total, s.goal);
  $("goal-text").textContent = `${s.total} / ${s.goal} labelled · ${s.closed} closed, ${s.open} open · ${s.demos} demos`;
  $("model-badge").textContent = s.model_version ? `assisted by detector v${s.model_version}` : "no detector yet";
  // the train button says what it needs before it is pressed, and stays off until then
  const enough = s.total >= MIN_TRAIN_LABELS && s.open > 0 && s.closed > 0;
  ($("train") as HTMLButtonElement).disabled = !enough || training;
  const why = $("train-why");
  why.textContent = enough
    ? `${s.total} labelled frames (${s.closed} closed, ${s.open} open): enough to train.`
    : `Training needs at least ${MIN_TRAIN_LABELS} labelled frames with both gripper states, open and closed; `
      + `there are ${s.total} (${s.closed} closed, ${s.open} open).`;
  why.className = enough ? "muted" : "bad";
}

async function openFrame(demoId: number, index: number): Promise<void> {
  if (!demo || demo.demo_id !== demoId || demoStale) {
    demo = await api<DemoFrames>(`/labels/demos/${demoId}`);
    demoStale = false;
  }
  frame = Math.max(0, Math.min(index, demo.frames.length - 1));
  const f = demo.frames[frame];
  // a frame's own label, else the detector's guess, else nothing: the gripper state is never
  // carried over from another frame (it changes exactly where it matters)
  edit = editFromFrame(f);
  // a label or the detector's guess is the starting point: only the annotator's changes are unsaved
  saved = f.label || f.prediction ? cloneEdit(edit) : { tips: [null, null], gripper: null };
  history = [];
  active = edit.tips[0] ? (edit.tips[1] ? 0 : 1) : 0;
  const next = new Image();
  next.src = `/api/demos/${demoId}/artifacts/frames/full/${f.name}`;
  await next.decode().catch(() => { throw new Error(`cannot load frame ${f.name}`); });
  const sameSize = img && img.naturalWidth === next.naturalWidth && img.naturalHeight === next.naturalHeight;
  img = next;
  if (!sameSize) fit(); // keep the zoom while stepping through one demo
  canvas.dataset.demo = String(demoId);
  canvas.dataset.frame = String(frame);
  history_replace();
  render();
}

function history_replace(): void {
  if (!demo) return;
  const u = new URL(location.href);
  u.searchParams.set("demo", String(demo.demo_id));
  u.searchParams.set("frame", String(frame));
  window.history.replaceState(null, "", u);
}

// "Saved frame 3" when the move saved the frame being left, for the next status line
function savedNote(before: number): string { return saves > before ? `${lastSaved} · ` : ""; }

async function nextUnlabelled(note = ""): Promise<void> {
  const before = saves;
  if (!(await leave())) return;
  note = note || savedNote(before);
  const here = demo ? `${demo.demo_id}:${frame}` : "";
  queue = queue.filter((q) => `${q.demo_id}:${q.frame}` !== here);
  if (queue.length === 0) {
    const skip = here ? `&skip=${here}` : "";
    queue = (await api<NextFrames>(`/labels/next?limit=10${skip}`)).items;
  }
  const q = queue.shift();
  if (!q) {
    if (!demo) { // nothing on the stage: say so once, not "Loading…" beside it
      $("where").textContent = "No frame to show.";
      $("hint").textContent = "";
      document.body.dataset.empty = "1";
    }
    status(`${note}Nothing left to label: every frame of every processed demo has a label.`);
    return;
  }
  await openFrame(q.demo_id, q.frame);
  status(`${note}Next: ${q.reason}`);
}

// Before leaving a frame: save finished edits, keep unfinished ones only if asked twice.
let warnedLeave = false;
async function leave(): Promise<boolean> {
  if (!dirty()) return true;
  if (complete()) return save();
  if (!warnedLeave) {
    warnedLeave = true;
    status("This frame has an unfinished label: place both tips (or mark them out of frame), or go again to drop it.", true);
    return false;
  }
  warnedLeave = false;
  return true;
}

async function step(delta: number): Promise<void> {
  if (!demo) return;
  const target = frame + delta;
  if (target < 0 || target >= demo.frames.length) return;
  const before = saves;
  if (!(await leave())) return;
  const note = savedNote(before);
  await openFrame(demo.demo_id, target);
  status(note ? note.slice(0, -3) : "");
}

// ---- editing ---------------------------------------------------------------------------------

function place(u: number, v: number): void {
  if (!img) return;
  const w = img.naturalWidth, h = img.naturalHeight;
  if (u < -0.5 || v < -0.5 || u > w - 0.5 || v > h - 0.5) return;
  push();
  const k = edit.tips[0] && edit.tips[1] ? nearest(u, v) : active;
  const vis: Visibility = edit.tips[k]?.visibility === "occluded" ? "occluded" : "visible";
  edit.tips[k] = { u: round(u), v: round(v), visibility: vis };
  edit.fromPrediction = false;
  active = edit.tips[1 - k] ? k : 1 - k;
  warnedLeave = false;
  render();
}

function nearest(u: number, v: number): number {
  if (edit.tips[active]?.visibility === "out_of_frame") return active;
  const d = edit.tips.map((t) => (t && t.visibility !== "out_of_frame" ? Math.hypot(t.u - u, t.v - v) : Infinity));
  return d[0] <= d[1] ? 0 : 1;
}

function round(x: number): number { return Math.round(x * 100) / 100; }

function setVisibility(k: number, vis: Visibility): void {
  push();
  const t = edit.tips[k];
  edit.tips[k] = t ? { ...t, visibility: vis } : { u: 0, v: 0, visibility: vis };
  if (vis !== "out_of_frame" && !t) edit.tips[k] = null; // a visible tip needs a click first
  if (!t && vis !== "out_of_frame") { active = k; status(`Click the ${k === 0 ? "left" : "right"} tip to place it`); }
  else if (vis === "out_of_frame" && !edit.tips[1 - k]) active = 1 - k;
  edit.fromPrediction = false;
  render();
}

function cycleVisibility(): void {
  const t = edit.tips[active];
  if (!t) { setVisibility(active, "out_of_frame"); return; } // the one state that needs no click
  const cur = VISIBILITIES.indexOf(t.visibility);
  setVisibility(active, VISIBILITIES[(cur + 1) % VISIBILITIES.length]);
}

function setGripper(g: 0 | 1 | null): void {
  push();
  edit.gripper = g;
  edit.fromPrediction = false;
  render();
}

function undo(): void {
  const prev = history.pop();
  if (!prev) { status("Nothing to undo on this frame"); return; }
  edit = prev;
  render();
}

async function save(): Promise<boolean> {
  const f = current();
  if (!demo || !f) return false;
  if (!complete()) {
    status("Place both fingertips first (or mark a tip out of frame with V)", true);
    return false;
  }
  const body = { tips: edit.tips as Tip[], gripper: edit.gripper };
  try {
    const lab = await api<FrameInfo["label"]>(`/labels/demos/${demo.demo_id}/frames/${frame}`,
      { method: "PUT", body: JSON.stringify(body) });
    f.label = lab;
    edit.fromPrediction = false;
    saved = cloneEdit(edit);
    saves += 1;
    lastSaved = `Saved frame ${frame + 1}` + (edit.gripper === null ? " (gripper unknown)" : edit.gripper ? " (closed)" : " (open)");
    status(lastSaved);
    warnedLeave = false;
    render();
    refreshSummary().catch(() => undefined);
    return true;
  } catch (e) {
    status(`Not saved: ${(e as Error).message}`, true);
    return false;
  }
}

async function deleteLabel(): Promise<void> {
  const f = current();
  if (!demo || !f || !f.label) return;
  await api(`/labels/demos/${demo.demo_id}/frames/${frame}`, { method: "DELETE" });
  f.label = null;
  saved = { tips: [null, null], gripper: null };
  status("Label deleted");
  render();
  refreshSummary().catch(() => undefined);
}

// ---- mouse and keys --------------------------------------------------------------------------

let drag: { x: number; y: number; ox: number; oy: number; moved: boolean; pan: boolean } | null = null;

canvas.addEventListener("pointerdown", (ev) => {
  canvas.focus();
  canvas.setPointerCapture(ev.pointerId);
  drag = { x: ev.clientX, y: ev.clientY, ox, oy, moved: false, pan: spaceDown || ev.button !== 0 };
});
canvas.addEventListener("pointermove", (ev) => {
  if (!drag) return;
  const dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
  if (!drag.moved && Math.hypot(dx, dy) < 4) return; // a click, not a drag
  drag.moved = true;
  ox = drag.ox + dx;
  oy = drag.oy + dy;
  canvas.classList.add("panning");
  draw();
});
canvas.addEventListener("pointerup", (ev) => {
  const d = drag;
  drag = null;
  canvas.classList.remove("panning");
  if (!d || d.moved || d.pan || ev.button !== 0) return;
  const r = canvas.getBoundingClientRect();
  place(...toImage(ev.clientX - r.left, ev.clientY - r.top));
});
canvas.addEventListener("contextmenu", (ev) => ev.preventDefault());
canvas.addEventListener("wheel", (ev) => {
  ev.preventDefault();
  const r = canvas.getBoundingClientRect();
  zoomAt(ev.clientX - r.left, ev.clientY - r.top, Math.exp(-ev.deltaY * 0.0015));
}, { passive: false });

function zoomAt(x: number, y: number, factor: number): void {
  if (!img) return;
  const r = canvas.getBoundingClientRect();
  const fitScale = Math.min(r.width / img.naturalWidth, r.height / img.naturalHeight);
  const s = Math.max(fitScale * 0.5, Math.min(scale * factor, fitScale * 40));
  // the image point under the cursor stays under the cursor
  ox = x - ((x - ox) / scale) * s;
  oy = y - ((y - oy) / scale) * s;
  scale = s;
  draw();
}

window.addEventListener("keydown", async (ev) => {
  const target = ev.target as HTMLElement;
  if (target && (target.tagName === "INPUT" || target.tagName === "TEXTAREA")) return;
  const k = ev.key;
  if (k === " ") { spaceDown = true; canvas.classList.add("pan-ready"); ev.preventDefault(); return; }
  if ((ev.ctrlKey || ev.metaKey) && k.toLowerCase() === "z") { ev.preventDefault(); undo(); return; }
  if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
  const r = canvas.getBoundingClientRect();
  const handled = true;
  switch (k) {
    // frames are the arrows, as on the demo page (A and D are accept / discard there, nothing here)
    case KEYS.nextFrame: await step(1); break;
    case KEYS.prevFrame: await step(-1); break;
    case "n": case "N": await nextUnlabelled(); break;
    case "s": case "S": await save(); break;
    case "Enter": if (await save()) await nextUnlabelled(`${lastSaved} · `); break;
    case "z": case "Z": case "u": case "U": undo(); break;
    case "v": case "V": cycleVisibility(); break;
    case "1": active = 0; render(); break;
    case "2": active = 1; render(); break;
    case "g": case "G": setGripper(edit.gripper === 1 ? 0 : 1); break;
    case "o": case "O": setGripper(0); break;
    case "c": case "C": setGripper(1); break;
    case "+": case "=": zoomAt(r.width / 2, r.height / 2, 1.25); break;
    case "-": zoomAt(r.width / 2, r.height / 2, 0.8); break;
    case "0": fit(); draw(); break;
    default: return;
  }
  if (handled) ev.preventDefault();
});
window.addEventListener("keyup", (ev) => {
  if (ev.key === " ") { spaceDown = false; canvas.classList.remove("pan-ready"); }
});
window.addEventListener("resize", () => { fit(); resize(); });
window.addEventListener("beforeunload", (ev) => { if (dirty()) ev.preventDefault(); });

document.querySelectorAll<HTMLButtonElement>("fieldset.tip").forEach((fs) => {
  const k = Number(fs.dataset.tip);
  fs.querySelectorAll<HTMLButtonElement>("[data-vis]").forEach((b) =>
    b.addEventListener("click", () => setVisibility(k, b.dataset.vis as Visibility)));
  fs.querySelector(".tip-pick")!.addEventListener("click", () => { active = k; render(); });
});
document.querySelectorAll<HTMLButtonElement>("#gripper [data-g]").forEach((b) =>
  b.addEventListener("click", () => setGripper(b.dataset.g === "" ? null : (Number(b.dataset.g) as 0 | 1))));
$("prev").addEventListener("click", () => step(-1));
$("next").addEventListener("click", () => step(1));
$("save").addEventListener("click", () => save());
$("next-unlabelled").addEventListener("click", () => nextUnlabelled());
$("undo").addEventListener("click", () => undo());
$("delete").addEventListener("click", () => deleteLabel());

// ---- detectors (admins train, accept and reject; annotators see which one assists them) -------

interface FingerModel {
  version: number; status: "trained" | "accepted" | "rejected"; n_labels: number; in_use: boolean; created_at: string;
  metrics: { held_out?: { pck5: number | null; gripper_accuracy: number | null; frames: number };
             train?: { pck5: number | null; gripper_accuracy: number | null } };
}
interface Job { id: number; status: string; progress: number; message: string; error: string | null; }
let isAdmin = false;

const pct = (x: number | null | undefined) => (x === null || x === undefined ? "–" : `${(100 * x).toFixed(1)} %`);

async function refreshModels(): Promise<void> {
  const models = await api<FingerModel[]>("/finger-models");
  const list = $("models");
  list.replaceChildren(...models.map((m) => {
    const h = m.metrics.held_out;
    const li = document.createElement("li");
    li.dataset.version = String(m.version);
    li.className = m.status + (m.in_use ? " in-use" : "");
    li.append(`v${m.version} · ${m.in_use ? "in use" : m.status} · ${m.n_labels} labels · held out: PCK@5 ${pct(h?.pck5)}, gripper ${pct(h?.gripper_accuracy)}`);
    if (isAdmin) {
      for (const action of ["accept", "reject"] as const) {
        if ((action === "accept" && m.status === "accepted") || (action === "reject" && m.status === "rejected")) continue;
        const b = document.createElement("button");
        b.type = "button";
        b.className = "quiet";
        b.textContent = action;
        b.addEventListener("click", async () => {
          try {
            await api(`/finger-models/${m.version}/${action}`, { method: "POST" });
            await Promise.all([refreshModels(), refreshSummary()]);
            queue = []; // the next frames and the pre-filled guesses depend on the detector in use
            demoStale = true;
          } catch (e) { $("models-status").textContent = (e as Error).message; }
        });
        li.append(" ", b);
      }
    }
    return li;
  }));
  if (!models.length) list.replaceChildren(Object.assign(document.createElement("li"), { textContent: "None trained yet." }));
}

// Training's progress and outcome, under the train button: in view where it was pressed.
function trainSays(text: string, kind: "" | "ok" | "error" = ""): void {
  const msg = $("train-status");
  msg.textContent = text;
  msg.className = kind;
  // once laid out (the text may wrap onto more lines): centred when any of it lies off screen
  requestAnimationFrame(() => {
    const r = msg.getBoundingClientRect();
    if (r.top < 0 || r.bottom > window.innerHeight) msg.scrollIntoView({ block: "center" });
  });
}

async function train(): Promise<void> {
  const bar = $("train-progress") as HTMLProgressElement;
  try {
    // ?train_steps=N shortens training (tests; a quick look); the job's default is 800 steps
    const steps = Number(new URLSearchParams(location.search).get("train_steps")) || undefined;
    let job = await api<Job>("/jobs", { method: "POST",
      body: JSON.stringify({ kind: "train_fingers", params: steps ? { steps } : {} }) });
    training = true;
    ($("train") as HTMLButtonElement).disabled = true;
    bar.hidden = false;
    while (!["succeeded", "failed", "cancelled"].includes(job.status)) {
      bar.value = job.progress;
      trainSays(`job ${job.id}: ${job.status} ${job.message}`);
      await new Promise((r) => setTimeout(r, 2000));
      job = await api<Job>(`/jobs/${job.id}`);
    }
    if (job.status === "succeeded") trainSays(`job ${job.id} made a new detector; accept it to use it`, "ok");
    else trainSays(`Training job ${job.id} ${job.status}${job.error ? `: ${job.error}` : ""}`, "error");
    await refreshModels();
  } catch (e) {
    trainSays(`Training did not start: ${problemText(e)}`, "error");
  } finally {
    training = false;
    bar.hidden = true;
    await refreshSummary().catch(() => undefined); // enables the button again if the labels allow
  }
}
$("train").addEventListener("click", () => train());

async function main(): Promise<void> {
  const me = await currentUser();
  if (!me) { location.href = "/?next=" + encodeURIComponent(location.pathname + location.search); return; }
  if (me.role === "demonstrator") {
    $("where").textContent = "Labelling is for annotators; ask an admin for the annotator role.";
    return;
  }
  isAdmin = me.role === "admin";
  installKeyHelp("label page", LABEL_KEYS);
  const keyList = $("key-list");
  keyList.replaceChildren();
  for (const k of [...LABEL_KEYS, ...SHARED_KEYS]) {
    const dt = document.createElement("dt"), dd = document.createElement("dd");
    dt.textContent = k.keys; dd.textContent = k.what;
    keyList.append(dt, dd);
  }
  $("keys-slot").replaceChildren(helpButton());
  $("train-box").hidden = !isAdmin;
  resize();
  refreshModels().catch(() => undefined);
  try {
    await refreshSummary();
    const p = new URLSearchParams(location.search);
    if (p.get("demo")) await openFrame(Number(p.get("demo")), Number(p.get("frame") || 0));
    else await nextUnlabelled();
  } catch (e) {
    status(e instanceof ApiError ? e.message : String(e), true);
  }
  canvas.focus();
}

main();
