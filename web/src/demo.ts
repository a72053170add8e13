// One demo under review: frames with the step's action drawn on them, plots over time (one axis per
// quantity), the 3D view (viser, in a frame of its own, kept in step with the scrubber both ways,
// enlarged or full screen on demand) and the verdict.
import { api, ApiError, CSRF, currentUser, Demo, el, QualityFlag, STATUS_TEXT, User } from "./lib/api";
import { DEMO_KEYS, helpButton, installKeyHelp, is, KEYS, typing } from "./lib/keys";
import { linePlot, PlotFrame, PlotOptions, Point, Series } from "./lib/plot";

interface Action { dx: [number, number, number]; rot_deg: number; segment: number; gripper: number | null; }
interface Frame {
  i: number; name: string; stamp: number; registered: boolean; brightness: number | null; sharpness: number | null;
  flags: string[]; gripper?: number | null; action?: Action;
}
interface Timeline { frames: Frame[]; flags: { flag: string; reason: string; frames: number[] }[]; width: number; height: number; }
type RGB = [number, number, number];
interface Viewer {
  id: string; url: string; frustums: number; points: number; clients: number; selected: number | null; selected_by: string; seq: number;
  legend: { time: RGB[]; flagged: RGB; selected: RGB };
}
interface Review { id: number; reviewer: string; reviewer_id: number; verdict: string; reason: string; comment: string; created_at: string; undone_at: string | null; flags: string[]; }

const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;
const params = new URLSearchParams(location.search);
const demoId = Number(params.get("id"));
let me: User;
let demo: Demo;
let tl: Timeline;
let current = 0;
let playing: number | null = null;
let viewer: Viewer | null = null;
let lastSeq = 0;
let maxPlane = 1e-9, maxDepth = 1e-9;
const images = new Map<number, HTMLImageElement>();
let reasons: Record<string, string> = {};
// the quality flags' registry (core/flags.py): each flag's title and why a flagged demo is unreliable
let flagInfo: Record<string, QualityFlag> = {};
const plotFrames = new Map<string, PlotFrame>();
// review time counts from when this page opened (not from when the queue handed the demo out)
let openedAt = performance.now();

function image(k: number): HTMLImageElement {
  let img = images.get(k);
  if (!img) {
    img = new Image();
    img.src = `/api/demos/${demoId}/artifacts/frames/full/${tl.frames[k].name}`;
    img.onload = () => { if (k === current) draw(); };
    images.set(k, img);
  }
  return img;
}

function arrow(ctx: CanvasRenderingContext2D, x0: number, y0: number, x1: number, y1: number, colour: string, width: number): void {
  const a = Math.atan2(y1 - y0, x1 - x0), head = Math.max(8, width * 3);
  ctx.strokeStyle = ctx.fillStyle = colour; ctx.lineWidth = width; ctx.lineCap = "round";
  ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(x1, y1);
  ctx.lineTo(x1 - head * Math.cos(a - 0.45), y1 - head * Math.sin(a - 0.45));
  ctx.lineTo(x1 - head * Math.cos(a + 0.45), y1 - head * Math.sin(a + 0.45));
  ctx.closePath(); ctx.fill();
}

function draw(): void {
  const c = $<HTMLCanvasElement>("frame"), ctx = c.getContext("2d")!;
  const f = tl.frames[current], img = image(current);
  ctx.fillStyle = "#222"; ctx.fillRect(0, 0, c.width, c.height);
  if (img.complete && img.naturalWidth) ctx.drawImage(img, 0, 0, c.width, c.height);
  const w = c.width, h = c.height;
  if (f.action) {
    // camera frame: x right, y down, z forward — the image plane's own axes
    const [dx, dy, dz] = f.action.dx, len = 0.28 * Math.min(w, h);
    const px = (dx / maxPlane) * len, py = (dy / maxPlane) * len;
    if (Math.hypot(px, py) > 2) {
      arrow(ctx, w / 2, h / 2, w / 2 + px, h / 2 + py, "rgba(0,0,0,.55)", 9);
      arrow(ctx, w / 2, h / 2, w / 2 + px, h / 2 + py, "#00e5ff", 5);
    }
    const dl = (dz / maxDepth) * 0.3 * h, x = w - 36;
    ctx.fillStyle = "rgba(0,0,0,.35)"; ctx.fillRect(x - 18, h / 2 - 0.32 * h, 36, 0.64 * h);
    if (Math.abs(dl) > 2) arrow(ctx, x, h / 2, x, h / 2 - dl, dz > 0 ? "#37d67a" : "#ff8a3d", 7);
  }
  const g = f.action?.gripper ?? f.gripper;
  ctx.font = "bold 18px system-ui, sans-serif";
  const label = g == null ? "gripper: no label" : g ? "gripper CLOSED" : "gripper open";
  ctx.fillStyle = g ? "#c62828" : g === 0 ? "#2e7d32" : "#555";
  ctx.fillRect(10, 10, ctx.measureText(label).width + 20, 30);
  ctx.fillStyle = "#fff"; ctx.fillText(label, 20, 32);
  if (!f.registered) { ctx.fillStyle = "rgba(120,120,120,.6)"; ctx.fillRect(0, 0, w, h); ctx.fillStyle = "#fff"; ctx.fillText("not reconstructed", 20, h - 20); }
  if (f.flags.length) {
    ctx.strokeStyle = "#e53935"; ctx.lineWidth = 6; ctx.strokeRect(3, 3, w - 6, h - 6);
    ctx.fillStyle = "#e53935"; ctx.fillText(f.flags.join(", "), 20, h - 20);
  }
  $<HTMLInputElement>("scrubber").value = String(current);
  const rot = f.action ? ` · turn ${f.action.rot_deg.toFixed(2)}°` : "";
  $("frame-info").textContent = `frame ${current + 1}/${tl.frames.length} · ${f.stamp.toFixed(2)} s${rot}`;
  document.body.dataset.frame = String(current);
  drawPlots();
  for (const k of [current + 1, current + 2, current - 1]) if (k >= 0 && k < tl.frames.length) image(k);
}

const rgb = (c: RGB) => `rgb(${c.join(",")})`;
const COLOURS = { dx: "#1565c0", dy: "#2e7d32", dz: "#ef6c00", turn: "#6a1b9a", gripper: "#c62828",
  brightness: "#b28704", sharpness: "#00838f", registered: "#455a64", limit: "#8a949c" };

/** Points (time, value) of the frames that have the value. */
function over(value: (f: Frame) => number | null | undefined): Point[] {
  return tl.frames.flatMap((f) => { const v = value(f); return v == null ? [] : [[f.stamp, v] as Point]; });
}

/** Flagged frames as time ranges, half a frame interval either side. */
function flaggedBands(): [number, number][] {
  const fr = tl.frames, n = fr.length;
  const interval = (k: number) => {
    const a = Math.max(k - 1, 0), b = Math.min(k + 1, n - 1);
    return b > a ? (fr[b].stamp - fr[a].stamp) / (b - a) : 0.04;
  };
  return fr.filter((f) => f.flags.length).map((f) => [f.stamp - interval(f.i) / 2, f.stamp + interval(f.i) / 2]);
}

function smallPlot(id: string, series: Series[], opts: Omit<PlotOptions, "xLabel" | "xMin" | "xMax" | "cursor" | "bands">): void {
  const fr = tl.frames;
  plotFrames.set(id, linePlot($<HTMLCanvasElement>(id), series, {
    xLabel: "time (s)", xMin: fr[0].stamp, xMax: Math.max(fr[fr.length - 1].stamp, fr[0].stamp + 1e-3),
    cursor: fr[current].stamp, bands: flaggedBands(), ...opts }));
}

function threshold(flag: string, key: string): number | null {
  const v = flagInfo[flag]?.thresholds?.[key];
  return typeof v === "number" ? v : null;
}

function drawPlots(): void {
  if (!tl.frames.length) return;
  const fr = tl.frames, ends = (v: number): Point[] => [[fr[0].stamp, v], [fr[fr.length - 1].stamp, v]];
  const dx = (k: 0 | 1 | 2) => over((f) => f.action?.dx[k]);
  smallPlot("plot-motion", [
    { name: "Δx right", colour: COLOURS.dx, points: dx(0) }, { name: "Δy down", colour: COLOURS.dy, points: dx(1) },
    { name: "Δz forward", colour: COLOURS.dz, points: dx(2) }],
  { yLabel: "× largest step", yZero: true, empty: "no actions: the demo has no reconstructed steps" });
  smallPlot("plot-turn", [{ name: "turn per step", colour: COLOURS.turn, points: over((f) => f.action?.rot_deg) }],
    { yLabel: "degrees", yZero: true, legend: false, empty: "no actions" });
  const grip = over((f) => f.action?.gripper ?? f.gripper);
  const noGripper = !grip.length;
  $("plot-gripper").hidden = noGripper;
  $("no-gripper").hidden = !noGripper;
  if (noGripper) $("no-gripper").textContent = "No gripper labels (no finger detector has labelled this demo yet): "
    + "open / closed is unknown for every frame.";
  else smallPlot("plot-gripper", [{ name: "gripper", colour: COLOURS.gripper, points: grip, step: true }],
    { yLabel: "gripper", yMin: 0, yMax: 1, yTicks: [[0, "open"], [1, "closed"]], legend: false });
  const dark = threshold("dark_frames", "dark_brightness");
  smallPlot("plot-brightness", [{ name: "brightness", colour: COLOURS.brightness, points: over((f) => f.brightness) },
    ...(dark != null ? [{ name: `dark below ${dark}`, colour: COLOURS.limit, points: ends(dark), dash: [4, 3], width: 1 }] : [])],
  { yLabel: "grey level", yMin: 0, yMax: 255, yZero: true, empty: "no image statistics" });
  const sharp = over((f) => f.sharpness), factor = threshold("motion_blur", "blur_factor");
  const median = sharp.length ? [...sharp.map((p) => p[1])].sort((a, b) => a - b)[Math.floor(sharp.length / 2)] : null;
  smallPlot("plot-sharpness", [{ name: "sharpness", colour: COLOURS.sharpness, points: sharp },
    ...(factor != null && median != null
      ? [{ name: `blurred below ${factor} × median`, colour: COLOURS.limit, points: ends(factor * median), dash: [4, 3], width: 1 }] : [])],
  { yLabel: "mean |gradient|", yZero: true, empty: "no image statistics" });
  smallPlot("plot-registered", [{ name: "reconstructed", colour: COLOURS.registered, points: over((f) => f.registered ? 1 : 0), step: true }],
    { yLabel: "pose", yMin: 0, yMax: 1, yTicks: [[0, "none"], [1, "found"]], legend: false });
  const t = $<HTMLCanvasElement>("ticks"), tc = t.getContext("2d")!;
  tc.clearRect(0, 0, t.width, t.height); tc.fillStyle = "#e53935";
  for (const f of tl.frames) if (f.flags.length) tc.fillRect((f.i / Math.max(1, tl.frames.length - 1)) * (t.width - 4), 0, 4, t.height);
  showLegendCursor();
}

/** The frame nearest to a time on the plots' x axis. */
function frameAt(stamp: number): number {
  let best = 0;
  for (const f of tl.frames) if (Math.abs(f.stamp - stamp) < Math.abs(tl.frames[best].stamp - stamp)) best = f.i;
  return best;
}

function seek(k: number, fromViewer = false): void {
  current = Math.max(0, Math.min(tl.frames.length - 1, k));
  draw();
  if (!fromViewer && viewer) scheduleSelect();
}

let selectTimer: number | undefined;
function scheduleSelect(): void {
  clearTimeout(selectTimer);
  selectTimer = window.setTimeout(async () => {
    if (!viewer) return;
    viewer = await api<Viewer>(`/viewer/${viewer.id}/select`, { method: "POST", body: JSON.stringify({ frame: current }) });
    lastSeq = viewer.seq;
    showViewer();
  }, 120);
}

/** The colours of the 3D view in words: the time scale as a bar from the first frame to the last
 * (the page's frame marked on it), flagged and selected frames. The colours come from the viewer
 * session, so the legend is the view's own. */
function showLegend(v: Viewer): void {
  const box = $("viewer-legend"), fr = tl.frames;
  if (box.dataset.ready) return;
  const bar = el("span", { class: "time-bar", id: "time-bar", style: `background: linear-gradient(to right, ${v.legend.time.map(rgb).join(", ")})` },
    el("span", { class: "time-cursor", id: "time-cursor" }));
  const swatch = (c: RGB, text: string, id: string) =>
    el("span", { class: "swatch-item" }, el("span", { class: "swatch", id, style: `background: ${rgb(c)}` }), text);
  box.replaceChildren(
    el("span", { class: "legend-title" }, "Frustums and path, by time:"),
    el("span", { class: "time-scale" }, el("span", {}, `first frame (${fr[0].stamp.toFixed(1)} s)`), bar,
      el("span", {}, `last (${fr[fr.length - 1].stamp.toFixed(1)} s)`)),
    swatch(v.legend.flagged, "flagged frame", "swatch-flagged"),
    swatch(v.legend.selected, "the frame shown here (enlarged)", "swatch-selected"));
  box.dataset.ready = "1";
  showLegendCursor();
}

function showLegendCursor(): void {
  const c = document.getElementById("time-cursor");
  if (c) c.style.left = `${(100 * current) / Math.max(1, tl.frames.length - 1)}%`;
}

/** Normal, across the page, or the whole screen: the view's frame follows its box. */
function setViewerSize(size: "normal" | "wide"): void {
  const wide = size === "wide";
  $("demo-page").classList.toggle("viewer-wide", wide);
  $("viewer").dataset.size = size;
  const b = $("viewer-wide");
  b.setAttribute("aria-pressed", String(wide));
  b.textContent = wide ? "Smaller 3D view" : "Enlarge 3D view";
  if (wide) $("viewer").scrollIntoView({ block: "nearest" });
}

function installViewerTools(): void {
  $("viewer-wide").addEventListener("click", () => setViewerSize($("viewer").dataset.size === "wide" ? "normal" : "wide"));
  $("viewer-full").addEventListener("click", () => {
    if (document.fullscreenElement) document.exitFullscreen().catch(() => undefined);
    else $("viewer").requestFullscreen().catch((e) => { $("viewer-info").textContent = `Full screen refused: ${(e as Error).message}`; });
  });
  document.addEventListener("fullscreenchange", () => {
    const full = document.fullscreenElement === $("viewer");
    $("viewer").classList.toggle("full", full);
    $("viewer-full").textContent = full ? "Leave full screen" : "Full screen";
  });
}

function showViewer(): void {
  if (!viewer) return;
  showLegend(viewer);
  const box = $("viewer");
  box.dataset.state = viewer.clients > 0 ? "connected" : "waiting";
  box.dataset.frustums = String(viewer.frustums);
  box.dataset.points = String(viewer.points);
  box.dataset.selected = viewer.selected == null ? "" : String(viewer.selected);
  $("viewer-info").textContent = `${viewer.frustums} camera frames, ${viewer.points} points · `
    + (viewer.clients > 0 ? "click a frustum to jump to its frame" : "connecting…");
}

async function openViewer(): Promise<void> {
  try {
    viewer = await api<Viewer>(`/demos/${demoId}/viewer`, { method: "POST" });
  } catch (e) {
    $("viewer").dataset.state = "unavailable";
    $("viewer-info").textContent = `No 3D view: ${(e as Error).message}`;
    return;
  }
  $<HTMLIFrameElement>("viewer-frame").src = viewer.url;
  showViewer();
  window.setInterval(async () => {
    if (!viewer || document.hidden) return;
    try { viewer = await api<Viewer>(`/viewer/${viewer.id}`); } catch { return; }
    if (viewer.seq !== lastSeq) {
      lastSeq = viewer.seq;
      if (viewer.selected_by === "viewer" && viewer.selected != null) seek(viewer.selected, true);
    }
    showViewer();
  }, 400);
  window.addEventListener("pagehide", () => {
    if (viewer) fetch(`/api/viewer/${viewer.id}`, { method: "DELETE", keepalive: true, headers: { "X-DemoAT-CSRF": "1" } });
  });
}

function say(text: string, cls = ""): void { const p = $("verdict-status"); p.textContent = text; p.className = cls; }

async function refresh(): Promise<void> {
  demo = await api<Demo>(`/demos/${demoId}`);
  $("title").textContent = `Demo #${demo.id} · ${demo.task}`;
  const m = demo.quality.metrics ?? {};
  $("meta").textContent = [`by ${demo.owner}`, demo.scene || "no scene", STATUS_TEXT[demo.status] ?? demo.status,
    m.registered != null ? `${m.registered}/${m.frames} frames reconstructed` : "",
    m.reprojection_px != null ? `reprojection ${Number(m.reprojection_px).toFixed(2)} px` : ""].filter(Boolean).join(" · ");
  document.body.dataset.status = demo.status;
  // each flag in words: what was found, and why that makes the demo unreliable (the registry's text)
  $("flags").replaceChildren(...(demo.quality.flags ?? []).map((f) => {
    const info = flagInfo[f.flag];
    const li = el("li", { class: "flag", "data-flag": f.flag, title: info ? `${f.flag}: ${info.measures}` : f.flag },
      el("strong", {}, info?.title ?? f.flag), ` — ${f.reason}.`,
      info ? el("span", { class: "why" }, ` Unreliable because ${info.why}.`) : "");
    if (f.frames.length) {
      li.append(el("span", { class: "muted" }, ` (frame ${f.frames[0] + 1}${f.frames.length > 1 ? ` and ${f.frames.length - 1} more` : ""})`));
      li.addEventListener("click", () => seek(f.frames[0]));
    }
    return li;
  }));
  const audit = await api<Review[]>(`/demos/${demoId}/reviews`);
  $("audit").replaceChildren(...audit.map((r) => el("li", { class: r.undone_at ? "undone" : "" },
    `${new Date(r.created_at).toLocaleString()} · ${r.reviewer}: ${r.verdict}`,
    r.reason ? ` (${reasons[r.reason] ?? r.reason})` : "", r.comment ? ` “${r.comment}”` : "",
    r.undone_at ? ` · undone ${new Date(r.undone_at).toLocaleTimeString()}` : "")));
  const held = demo.claimed_by_id != null && demo.claimed_by_id !== me.id && demo.status === "needs_review";
  for (const id of ["accept", "discard"]) $<HTMLButtonElement>(id).disabled = held;
  if (held) say("Another annotator is reviewing this demo now.", "bad");
  document.body.dataset.claimed = mine() ? "mine" : "";
}

async function verdict(kind: "accept" | "discard"): Promise<void> {
  const reason = $<HTMLSelectElement>("reason").value, comment = $<HTMLTextAreaElement>("comment").value;
  if (kind === "discard" && !reason) {
    say("Pick a reason in the list (↑/↓ or click), then press D or Enter to discard.", "bad");
    $("reason").focus();
    return;
  }
  const seconds = Math.round((performance.now() - openedAt) / 100) / 10;
  try {
    await api(`/demos/${demoId}/reviews`, { method: "POST",
      body: JSON.stringify({ verdict: kind, reason: kind === "discard" ? reason : "", comment, seconds }) });
    say(kind === "accept" ? "Accepted. N: next demo · U: undo"
      : `Discarded (${reasons[reason] ?? reason}). N: next demo · U: undo`, "ok");
    await refresh();
  } catch (e) { say((e as Error).message, "bad"); }
  showFeedback();
}

/** After a verdict or an undo the confirmation and the audit trail come into view (they sit below
 * the 3D view, under the fold of a laptop's screen). */
function showFeedback(): void {
  const box = $("feedback"), r = box.getBoundingClientRect();
  if (r.top >= 0 && r.bottom <= window.innerHeight) return;
  // centred, so that a line appearing above (the 3D view's legend) cannot push it out again
  box.scrollIntoView({ block: r.height > 0.8 * window.innerHeight ? "start" : "center" });
}

async function undo(): Promise<void> {
  try { await api(`/demos/${demoId}/reviews/undo`, { method: "POST" }); say("Your verdict was undone.", "ok"); await refresh(); }
  catch (e) { say((e as Error).message, "bad"); }
  showFeedback();
}

async function nextDemo(): Promise<void> {
  if (demo.status === "needs_review" && demo.claimed_by_id === me.id)
    await api(`/review/${demoId}/release`, { method: "POST" }).catch(() => null);
  const r = await api<{ demo: Demo | null }>("/review/next", { method: "POST", body: JSON.stringify({ skip: [demoId] }) });
  if (r.demo) location.href = `/demo.html?id=${r.demo.id}&queue=1`;
  else say("Nothing else is waiting for review.", "ok");
}

function togglePlay(): void {
  if (playing != null) { clearInterval(playing); playing = null; $("play").textContent = "▶"; return; }
  $("play").textContent = "❚❚";
  playing = window.setInterval(() => { if (current >= tl.frames.length - 1) togglePlay(); else seek(current + 1); }, 100);
}

function keys(e: KeyboardEvent): void {
  const t = e.target as HTMLElement;
  if (typing(t) || e.ctrlKey || e.metaKey || e.altKey) return;
  const inReason = t instanceof HTMLSelectElement && t.id === "reason";
  const flagged = tl.frames.filter((f) => f.flags.length).map((f) => f.i);
  if (e.key === KEYS.nextFrame) {
    e.preventDefault();
    seek(e.shiftKey ? (flagged.find((k) => k > current) ?? current) : current + 1);
  } else if (e.key === KEYS.prevFrame) {
    e.preventDefault();
    seek(e.shiftKey ? ([...flagged].reverse().find((k) => k < current) ?? current) : current - 1);
  } else if (e.key === " " && !inReason) { e.preventDefault(); togglePlay(); }
  // letters are the page's keys even in the reason list: a letter there must never pick a reason
  // by type-ahead (D focuses the list; only ↑/↓, a click or a tap chooses one)
  else if (is(e, "a")) { e.preventDefault(); verdict("accept"); }
  else if (is(e, "d")) { e.preventDefault(); verdict("discard"); }
  else if (is(e, KEYS.undo)) { e.preventDefault(); undo(); }
  else if (is(e, KEYS.next)) { e.preventDefault(); nextDemo(); }
  else if (e.key === "Enter" && inReason) { e.preventDefault(); verdict("discard"); }
  else if (inReason && e.key.length === 1) e.preventDefault(); // no type-ahead in the reason list
}

// The claim is released when the page goes away (closed, reloaded, back to the list), so nobody
// else is locked out until it expires; it is taken again if the page comes back from the cache.
function mine(): boolean { return !!demo && !!me && demo.status === "needs_review" && demo.claimed_by_id === me.id; }

function releaseOnLeave(): void {
  const release = () => {
    if (!mine()) return;
    // sendBeacon cannot send the CSRF header the API asks of cookie requests: fetch keepalive can
    fetch(`/api/review/${demoId}/release`, { method: "POST", keepalive: true, credentials: "same-origin", headers: { ...CSRF } })
      .catch(() => undefined);
    demo.claimed_by_id = null;
  };
  // beforeunload too, and first: a tab closed on a loaded machine may be torn down before its
  // pagehide runs (the page shows no prompt, so the unload always goes on; once released, the
  // second call sends nothing)
  window.addEventListener("beforeunload", release);
  window.addEventListener("pagehide", release);
  window.addEventListener("pageshow", (e) => {
    if (!e.persisted || !demo) return;
    openedAt = performance.now();
    claimIfFree().catch(() => undefined);
  });
}

async function claimIfFree(): Promise<void> {
  await refresh();
  if (demo.status === "needs_review" && (demo.claimed_by_id == null || demo.claimed_by_id === me.id))
    await api(`/review/${demoId}/claim`, { method: "POST" }).then(refresh).catch(() => null);
}

async function main(): Promise<void> {
  const user = await currentUser();
  if (!user) { location.href = "/?next=" + encodeURIComponent(location.pathname + location.search); return; }
  me = user;
  $("who").textContent = `${me.username} (${me.role})`;
  installKeyHelp("demo page", DEMO_KEYS);
  $("keys-slot").replaceChildren(helpButton());
  const [reasonList, flagList] = await Promise.all([api<Record<string, string>>("/review/reasons"),
    api<QualityFlag[]>("/review/flags").catch(() => [] as QualityFlag[])]);
  reasons = reasonList;
  flagInfo = Object.fromEntries(flagList.map((f) => [f.name, f]));
  const sel = $<HTMLSelectElement>("reason");
  for (const [k, v] of Object.entries(reasons)) sel.append(el("option", { value: k }, v));
  try {
    tl = await api<Timeline>(`/demos/${demoId}/timeline`);
  } catch (e) {
    $("title").textContent = `Demo #${demoId}`;
    say(e instanceof ApiError ? e.message : String(e), "bad");
    return;
  }
  for (const f of tl.frames) if (f.action) {
    maxPlane = Math.max(maxPlane, Math.hypot(f.action.dx[0], f.action.dx[1]));
    maxDepth = Math.max(maxDepth, Math.abs(f.action.dx[2]));
  }
  const c = $<HTMLCanvasElement>("frame");
  if (tl.width && tl.height) c.height = Math.round(c.width * tl.height / tl.width);
  const s = $<HTMLInputElement>("scrubber");
  s.max = String(tl.frames.length - 1);
  s.addEventListener("input", () => seek(Number(s.value)));
  for (const id of ["plot-motion", "plot-turn", "plot-gripper", "plot-brightness", "plot-sharpness", "plot-registered"]) {
    $(id).addEventListener("click", (e) => { const p = plotFrames.get(id); if (p) seek(frameAt(p.xAt(e.clientX))); });
  }
  $("ticks").addEventListener("click", (e) => {
    const r = $("ticks").getBoundingClientRect();
    seek(Math.round(((e.clientX - r.left) / r.width) * (tl.frames.length - 1)));
  });
  // the plots are sized from their boxes: redraw when the page's width changes
  let resizeTimer: number | undefined;
  window.addEventListener("resize", () => { clearTimeout(resizeTimer); resizeTimer = window.setTimeout(drawPlots, 100); });
  installViewerTools();
  $("play").addEventListener("click", togglePlay);
  $("accept").addEventListener("click", () => verdict("accept"));
  $("discard").addEventListener("click", () => verdict("discard"));
  $("undo").addEventListener("click", undo);
  $("next-demo").addEventListener("click", nextDemo);
  document.addEventListener("keydown", keys);
  // a demo handed out by the queue is already ours; claiming again renews it (and covers a reload,
  // whose pagehide released it)
  await claimIfFree();
  releaseOnLeave();
  seek(0);
  openViewer();
}

main();
