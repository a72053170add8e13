// The robots page (admins): registered robot controllers with their live status and camera, arming,
// reset and an always-visible e-stop per robot; deployments launched on them (policy version, split,
// episodes, control mode) and followed to their episodes, with the success rate's Wilson 95 %
// interval, each episode's video and its 3D view (the demos' viser view of the tool's measured path, a
// frustum per step, synced with the video), and the operator's verdict (success, or failure with its reason).
import { api, ApiError, CSRF, currentUser, el } from "./lib/api";
import { $, FINISHED, fmtDate, Job, Policy, showJobState } from "./lib/ml";
import { Milestone, pct, rateBar } from "./lib/rates";

interface Robot {
  id: number; name: string; url: string; driver: string; status: Record<string, unknown>; online: boolean;
  last_seen: string | null; created_at: string;
}
interface Episode {
  id: number; job_id: number | null; index: number; seed: number | null; outcome: string; success: boolean | null;
  steps: number; summary: Record<string, unknown>; operator_note: string; task: string; split: string;
  failure_mode?: string;  // how it failed, where the simulator judged it (core.evaluation.failure_mode)
}
interface Viewer { id: string; url: string; frustums: number; clients: number; selected: number | null;
  selected_by: string; seq: number; episode_id: number | null; }
interface Episodes {
  items: Episode[]; episodes: number; judged: number; successes: number; success_rate: number; ci95: [number, number];
  outcomes: Record<string, number>;
  milestone: Milestone | null;
}

const ROBOT_POLL_MS = 2000, CAMERA_MS = 500, JOBS_POLL_MS = 2000, VIEWER_POLL_MS = 500;
let robots: Robot[] = [];
const robotName = new Map<number, string>();

/** An API error in words: FastAPI's validation list becomes "field: what is wrong; …". */
function words(e: unknown): string {
  if (!(e instanceof ApiError)) return (e as Error).message || String(e);
  try {
    const d = JSON.parse(e.message);
    if (Array.isArray(d)) {
      return d.map((x) => {
        const loc = (Array.isArray(x.loc) ? x.loc : []).filter((p: unknown) => p !== "body" && p !== "params").join(".");
        return loc ? `${loc}: ${x.msg}` : String(x.msg);
      }).join("; ");
    }
  } catch { /* plain text */ }
  return e.message;
}

const yes = (v: unknown) => (v ? "yes" : "no");

// --- robots -------------------------------------------------------------------------------------

interface Card { robot: Robot; card: HTMLElement; estop: HTMLButtonElement; camera: number; frames: number; url: string | null; }
const cards = new Map<number, Card>();

function statusRow(name: string, key: string): HTMLElement[] {
  return [el("dt", {}, name), el("dd", { "data-field": key }, "—")];
}

function robotCard(r: Robot): Card {
  const buttons = (["arm", "disarm", "reset"] as const).map((cmd) => {
    const b = el("button", { type: "button", class: `small-btn ${cmd}${cmd === "arm" ? "" : " secondary"}`, "data-cmd": cmd },
      cmd[0].toUpperCase() + cmd.slice(1));
    b.addEventListener("click", () => command(r.id, cmd));
    return b;
  });
  const img = el("img", { alt: `live camera of ${r.name}`, class: "camera-img" });
  const card = el("article", { class: "robot", "data-robot": String(r.id) },
    el("div", { class: "robot-head" }, el("strong", { class: "robot-name" }, r.name),
      el("span", { class: "badge driver" }, r.driver), el("span", { class: "badge online" })),
    el("div", { class: "robot-body" },
      el("figure", { class: "camera", "data-state": "loading" }, img,
        el("figcaption", { class: "camera-offline" }, "offline")),
      el("dl", { class: "robot-status" }, ...statusRow("Armed", "armed"), ...statusRow("Safety", "safety"),
        ...statusRow("Fault", "fault"), ...statusRow("Busy", "busy"), ...statusRow("Task", "task"),
        ...statusRow("Last seen", "last_seen"))),
    el("p", { class: "robot-url muted small" }, r.url),
    el("div", { class: "robot-actions" }, ...buttons),
    el("p", { class: "robot-msg small", role: "status" }));
  const estop = el("button", { type: "button", class: "estop", "data-robot": String(r.id),
    "aria-label": `emergency stop ${r.name}` }, el("span", { class: "estop-word" }, "E-STOP"),
    el("span", { class: "estop-name" }, r.name));
  estop.addEventListener("click", () => emergencyStop(r.id));
  return { robot: r, card, estop, camera: 0, frames: 0, url: null };
}

function field(card: HTMLElement, key: string, text: string, cls = ""): void {
  const dd = card.querySelector<HTMLElement>(`dd[data-field='${key}']`)!;
  dd.textContent = text;
  dd.className = cls;
}

function updateCard(c: Card, r: Robot): void {
  c.robot = r;
  const s = r.status ?? {};
  const safety = String(s.safety ?? (s.estopped ? "estopped" : "—"));
  const card = c.card;
  card.dataset.online = String(r.online);
  card.dataset.safety = safety;
  card.dataset.armed = String(Boolean(s.armed));
  const badge = card.querySelector<HTMLElement>(".badge.online")!;
  badge.textContent = r.online ? "online" : "offline";
  badge.className = `badge online ${r.online ? "is-online" : "is-offline"}`;
  badge.title = r.online ? "" : String(s.error ?? "");
  field(card, "armed", yes(s.armed), s.armed ? "warn" : "");
  field(card, "safety", safety, safety === "estopped" || safety.startsWith("stopped") ? "bad strong" : "");
  field(card, "fault", s.fault ? String(s.fault) : "none", s.fault ? "bad" : "");
  field(card, "busy", s.busy ? `yes${s.current_episode ? ` (${s.current_episode})` : ""}` : "no");
  field(card, "task", s.task ? String(s.task) : "—");
  field(card, "last_seen", fmtDate(r.last_seen));
  if (!r.online && s.error) card.querySelector(".robot-url")!.textContent = `${r.url} · ${s.error}`;
  else card.querySelector(".robot-url")!.textContent = r.url;
  const dis = card.querySelectorAll<HTMLButtonElement>("button[data-cmd]");
  for (const b of dis) b.disabled = !r.online;
  c.estop.dataset.safety = safety;
  c.estop.classList.toggle("latched", safety === "estopped");
}

async function loadRobots(): Promise<void> {
  try {
    robots = await api<Robot[]>("/robots");
  } catch (e) {
    $("robots-note").textContent = `Could not list the robots: ${words(e)}`;
    return;
  }
  for (const r of robots) robotName.set(r.id, r.name);
  const seen = new Set(robots.map((r) => r.id));
  for (const [id, c] of cards) {
    if (!seen.has(id)) { clearTimeout(c.camera); c.card.remove(); c.estop.remove(); cards.delete(id); }
  }
  for (const r of robots) {
    let c = cards.get(r.id);
    if (!c) {
      c = robotCard(r);
      cards.set(r.id, c);
      startCamera(c);
    }
    updateCard(c, r);
  }
  const box = $("robots"), bar = $("estop-bar");
  const order = robots.map((r) => cards.get(r.id)!);
  if (order.some((c, i) => box.children[i] !== c.card) || box.children.length !== order.length)
    box.replaceChildren(...order.map((c) => c.card));
  const buttons = order.map((c) => c.estop);
  if (buttons.some((b, i) => bar.children[i + 1] !== b) || bar.children.length !== buttons.length + 1)
    bar.replaceChildren($("estop-none"), ...buttons);
  $("estop-none").hidden = robots.length > 0;
  const online = robots.filter((r) => r.online).length;
  $("robots-note").textContent = robots.length
    ? `${online} of ${robots.length} online · status every ${ROBOT_POLL_MS / 1000} s`
    : "None registered yet: register a controller with the form.";
  robotOptions();
}

function robotOptions(): void {
  const sel = $<HTMLFormElement>("deploy").elements.namedItem("robot_id") as HTMLSelectElement;
  const want = robots.map((r) => `${r.id}:${r.name} (${r.driver}${r.online ? "" : ", offline"})`).join("|");
  if (sel.dataset.options === want) return;
  const keep = sel.value;
  sel.replaceChildren(...robots.map((r) => el("option", { value: String(r.id) },
    `${r.name} (${r.driver}${r.online ? "" : ", offline"})`)));
  if (!robots.length) sel.append(el("option", { value: "" }, "no robot registered"));
  if (keep && robots.some((r) => String(r.id) === keep)) sel.value = keep;
  sel.dataset.options = want;
}

function robotPoll(): void {
  const next = () => window.setTimeout(robotPoll, ROBOT_POLL_MS);
  if (document.hidden) { next(); return; }
  loadRobots().finally(next);
}

async function command(id: number, cmd: "arm" | "disarm" | "reset"): Promise<void> {
  const c = cards.get(id);
  if (!c) return;
  const msg = c.card.querySelector<HTMLElement>(".robot-msg")!;
  msg.className = "robot-msg small";
  msg.textContent = `${cmd}…`;
  try {
    const r = await api<Robot>(`/robots/${id}/${cmd}`, { method: "POST", body: "{}" });
    updateCard(c, r);
    msg.textContent = { arm: "Armed: it may move when a deployment runs.", disarm: "Disarmed: nothing moves.",
      reset: "Reset: the e-stop or fault is released; the robot stays disarmed." }[cmd];
    const banner = $("estop-msg");
    if (cmd === "reset" && banner.dataset.robot === String(id)) banner.hidden = true;
  } catch (e) {
    msg.className = "robot-msg small bad";
    msg.textContent = `${cmd[0].toUpperCase() + cmd.slice(1)} refused: ${words(e)}`;
  }
}

async function emergencyStop(id: number): Promise<void> {
  const c = cards.get(id);
  const name = c?.robot.name ?? `robot ${id}`;
  const msg = $("estop-msg");
  msg.hidden = false;
  msg.dataset.robot = String(id);
  msg.className = "estop-msg";
  msg.textContent = `Stopping ${name}…`;
  try {
    const r = await api<Robot>(`/robots/${id}/estop`, { method: "POST", body: "{}" });
    if (c) updateCard(c, r);
    msg.className = "estop-msg stopped";
    msg.textContent = `${name} is e-stopped (safety: ${r.status?.safety ?? "?"}). Reset releases it; it stays disarmed.`;
  } catch (e) {
    msg.className = "estop-msg failed";
    msg.textContent = `E-STOP of ${name} FAILED: ${words(e)} — stop it at the robot (hardware stop) now.`;
  }
}

// --- the live camera ----------------------------------------------------------------------------

function startCamera(c: Card): void {
  const fig = c.card.querySelector<HTMLElement>("figure.camera")!;
  const img = fig.querySelector<HTMLImageElement>("img")!;
  const tick = async () => {
    if (!cards.has(c.robot.id)) return;
    if (document.hidden) { c.camera = window.setTimeout(tick, CAMERA_MS); return; }
    try {
      const res = await fetch(`/api/robots/${c.robot.id}/camera.jpg`, { credentials: "same-origin", cache: "no-store" });
      if (!res.ok) throw new Error(String(res.status));
      const url = URL.createObjectURL(await res.blob());
      await new Promise<void>((ok, bad) => { img.onload = () => ok(); img.onerror = () => bad(new Error("decode")); img.src = url; });
      if (c.url) URL.revokeObjectURL(c.url);
      c.url = url;
      c.frames++;
      fig.dataset.state = "live";
      fig.dataset.frames = String(c.frames);
    } catch {
      fig.dataset.state = "offline";
    }
    if (cards.has(c.robot.id)) c.camera = window.setTimeout(tick, CAMERA_MS);
  };
  tick();
}

// --- register -----------------------------------------------------------------------------------

async function register(ev: Event): Promise<void> {
  ev.preventDefault();
  const form = $<HTMLFormElement>("register"), err = $("register-error"), send = $<HTMLButtonElement>("register-send");
  const v = (n: string) => (form.elements.namedItem(n) as HTMLInputElement).value.trim();
  err.className = "bad span";
  err.textContent = "";
  send.disabled = true;
  try {
    const r = await api<Robot>("/robots", { method: "POST",
      body: JSON.stringify({ name: v("name"), url: v("url"), driver: v("driver"), token: v("token") }) });
    err.className = "ok span";
    err.textContent = `Registered ${r.name}: ${r.online ? "online" : "offline"}.`;
    (form.elements.namedItem("token") as HTMLInputElement).value = "";
    await loadRobots();
  } catch (e) {
    const why = e instanceof ApiError && e.status === 409 ? "Already registered" : "Not registered";
    err.textContent = `${why}: ${words(e)}`;
  } finally {
    send.disabled = false;
  }
}

// --- deploy -------------------------------------------------------------------------------------

async function loadPolicies(): Promise<void> {
  const sel = $<HTMLFormElement>("deploy").elements.namedItem("policy_version") as HTMLSelectElement;
  let list: Policy[] = [];
  try { list = await api<Policy[]>("/policies"); } catch (e) { $("deploy-error").textContent = words(e); }
  const usable = list.filter((p) => p.status !== "rejected").sort((a, b) => b.version - a.version);
  const keep = sel.value;
  sel.replaceChildren(...usable.map((p) => el("option", { value: String(p.version) },
    `v${p.version} · ${p.task} · ${p.model} · ${p.status}${p.in_use ? " · in use" : ""}`)));
  if (!usable.length) sel.append(el("option", { value: "" }, "no policy yet: train one on the policies page"));
  const inUse = usable.find((p) => p.in_use);
  if (keep && usable.some((p) => String(p.version) === keep)) sel.value = keep;
  else if (inUse) sel.value = String(inUse.version);
}

async function deploy(ev: Event): Promise<void> {
  ev.preventDefault();
  const form = $<HTMLFormElement>("deploy"), err = $("deploy-error"), send = $<HTMLButtonElement>("deploy-send");
  const v = (n: string) => (form.elements.namedItem(n) as HTMLInputElement).value.trim();
  err.className = "bad span";
  if (!v("policy_version")) { err.textContent = "Choose a policy version: none is trained yet."; return; }
  if (!v("robot_id")) { err.textContent = "Choose a robot: register one first."; return; }
  const num = (n: string) => (v(n) === "" ? undefined : Number(v(n)));
  const others = v("ensemble_with").split(/[\s,+]+/).filter(Boolean).map((x) => Number(x.replace(/^v/i, "")));
  if (others.some((x) => !Number.isInteger(x))) {
    err.textContent = "Ensemble with: policy versions, separated by commas (e.g. 4, 5).";
    return;
  }
  const params: Record<string, unknown> = {
    policy_version: Number(v("policy_version")), robot_id: Number(v("robot_id")), episodes: num("episodes"),
    split: v("split"), max_steps: num("max_steps"), mode: v("mode"), rate_hz: num("rate_hz"),
    step_length_m: num("step_length_m"), min_step_norm: num("min_step_norm"), test_crops: num("test_crops"),
  };
  if (v("registry_url")) params.registry_url = v("registry_url");
  if (others.length) params.ensemble_with = others;
  for (const k of Object.keys(params)) if (params[k] === undefined) delete params[k];
  err.textContent = "";
  send.disabled = true;
  try {
    const job = await api<Job>("/jobs", { method: "POST", body: JSON.stringify({ kind: "deploy_policy", params }) });
    err.className = "ok span";
    err.textContent = `Deployment job #${job.id} launched.`;
    openJobs.add(job.id);
    await loadJobs();
  } catch (e) {
    const s = e instanceof ApiError ? e.status : 0;
    const why = s === 409 ? "Refused by the robot's state" : s === 422 ? "Refused, check the fields" : "Not launched";
    err.textContent = `${why}: ${words(e)}`;
  } finally {
    send.disabled = false;
  }
}

// --- deployment jobs and their episodes ---------------------------------------------------------

interface JobCard { job: Job; card: HTMLElement; rows: Map<number, HTMLElement>; finalEpisodes: boolean; loading: boolean; }
const jobCards = new Map<number, JobCard>();
const openJobs = new Set<number>();

function paramText(p: Record<string, unknown>): string {
  return [`${p.episodes ?? "?"} episode${p.episodes === 1 ? "" : "s"}`, String(p.split ?? "heldout"),
    `${p.mode ?? "stepwise"} at ${p.rate_hz ?? "?"} Hz`, `max ${p.max_steps ?? "?"} steps`,
    p.step_length_m != null ? `step ${p.step_length_m} m` : "default step length",
    ...(p.min_step_norm != null ? [`least step ${p.min_step_norm}`] : [])].join(" · ");
}

function jobCard(job: Job): JobCard {
  const cancel = el("button", { type: "button", class: "cancel secondary" }, "Cancel");
  cancel.addEventListener("click", () => cancelJob(job.id));
  const box = el("details", { class: "episodes-box" }, el("summary", {}, "Episodes"),
    el("div", { class: "rate" }), el("div", { class: "scroll" },
      el("table", { class: "ml-table episodes" },
        el("thead", {}, el("tr", {}, ...["#", "Seed", "Outcome", "Verdict", "Steps", "Note", "Record", "Mark"]
          .map((h) => el("th", {}, h)))),
        el("tbody"))),
    el("p", { class: "episodes-msg small muted" }));
  const card = el("article", { class: "job deploy-job", "data-job": String(job.id) },
    el("div", { class: "job-head" }, el("strong", { class: "job-title" }), el("span", { class: "badge" }), cancel),
    el("p", { class: "muted small" }, paramText(job.params)),
    el("progress", { max: "1", value: "0" }),
    el("p", { class: "job-message small" }),
    box);
  const jc: JobCard = { job, card, rows: new Map(), finalEpisodes: false, loading: false };
  if (openJobs.has(job.id)) (box as HTMLDetailsElement).open = true;
  box.addEventListener("toggle", () => {
    if ((box as HTMLDetailsElement).open) { openJobs.add(job.id); loadEpisodes(jc); } else openJobs.delete(job.id);
  });
  return jc;
}

function updateJob(jc: JobCard): void {
  const { job, card } = jc, p = job.params;
  showJobState(card, job);
  const rid = Number(p.robot_id);
  card.querySelector(".job-title")!.textContent =
    `Job #${job.id} · policy ${[p.policy_version, ...((p.ensemble_with as number[] | undefined) ?? [])].map((x) => `v${x}`).join(" + ")}` +
    ` on ${robotName.get(rid) ?? `robot ${rid}`}`;
  const msg = card.querySelector<HTMLElement>(".job-message")!;
  if (job.status === "failed") msg.replaceChildren(el("span", { class: "bad" }, `Failed: ${job.error ?? job.message}`));
  else if (job.status === "cancelled") msg.textContent = `Cancelled${job.message ? ` at ${job.message}` : ""}`;
  else if (job.status === "succeeded") msg.textContent = `Finished ${fmtDate(job.finished_at)}${job.message ? ` · ${job.message}` : ""}`;
  else msg.textContent = job.message || (job.status === "queued" ? "waiting for a worker…" : "starting…");
}

function rateText(s: Episodes): string {
  if (!s.episodes) return "No episode recorded yet.";
  const outcomes = Object.entries(s.outcomes ?? {}).map(([k, n]) => `${k} ${n}`).join(", ");
  if (!s.judged) return `${s.episodes} episode${s.episodes === 1 ? "" : "s"} (${outcomes}), none judged yet.`;
  const m = s.milestone;
  return `${s.successes}/${s.judged} judged successes: ${pct(s.success_rate)}, Wilson 95 % [${pct(s.ci95[0])}, ${pct(s.ci95[1])}]`
    + (m ? ` · ${m.name} ${m.count}/${m.judged} (${pct(m.rate)})` : "") + ` · ${s.episodes} recorded (${outcomes})`;
}

function episodeRow(e: Episode, fps: number): HTMLElement {
  const video = el("button", { type: "button", class: "small-btn secondary video-btn" }, "Video");
  const view3d = el("button", { type: "button", class: "small-btn secondary view3d-btn",
    title: "The tool's path in 3D, a frustum per step, beside the video" }, "3D");
  const reason = el("input", { class: "reason", placeholder: "reason, if it failed", maxlength: "2000",
    "aria-label": `reason episode ${e.index + 1} failed` });
  const ok = el("button", { type: "button", class: "small-btn accept mark-success" }, "Success");
  const bad = el("button", { type: "button", class: "small-btn discard mark-failure" }, "Failure");
  const tr = el("tr", { "data-episode": String(e.id), "data-index": String(e.index) },
    el("td", { class: "idx" }), el("td", { class: "seed" }), el("td", { class: "outcome" }), el("td", { class: "verdict" }),
    el("td", { class: "steps" }), el("td", { class: "note" }), el("td", { class: "record" }, video, view3d),
    el("td", { class: "mark" }, el("div", { class: "mark-box" }, reason, ok, bad), el("span", { class: "mark-msg small" })));
  video.addEventListener("click", () => toggleVideo(tr, e.id));
  view3d.addEventListener("click", () => toggleView3d(tr, e.id, fps));
  ok.addEventListener("click", () => mark(tr, e.id, true, reason.value.trim()));
  bad.addEventListener("click", () => {
    if (!reason.value.trim()) {
      tr.querySelector(".mark-msg")!.textContent = "Say why it failed first.";
      reason.focus();
      return;
    }
    mark(tr, e.id, false, reason.value.trim());
  });
  return tr;
}

function fillRow(tr: HTMLElement, e: Episode): void {
  const set = (cls: string, text: string) => { tr.querySelector(`td.${cls}`)!.textContent = text; };
  set("idx", String(e.index + 1));
  set("seed", e.seed == null ? "—" : String(e.seed));
  const how = e.failure_mode && !["success", "unjudged"].includes(e.failure_mode)
    ? el("div", { class: "small muted failure-mode" }, e.failure_mode) : "";
  tr.querySelector("td.outcome")!.replaceChildren(el("span", { class: `badge outcome-${e.outcome}` }, e.outcome), how);
  set("verdict", e.success == null ? "not judged" : e.success ? "✓ success" : "✗ failure");
  tr.querySelector("td.verdict")!.className = `verdict ${e.success == null ? "muted" : e.success ? "ok" : "bad"}`;
  set("steps", String(e.steps));
  set("note", e.operator_note || "");
  tr.dataset.success = e.success == null ? "" : String(e.success);
}

function toggleVideo(tr: HTMLElement, id: number): void {
  const next = tr.nextElementSibling as HTMLElement | null;
  if (next?.classList.contains("video-row")) { next.remove(); return; }
  if (next?.classList.contains("view3d-row")) closeView3d(next);
  const v = el("video", { controls: "", preload: "metadata", playsinline: "", muted: "",
    src: `/api/evaluation-episodes/${id}/files/video.mp4`, class: "episode-video" });
  v.addEventListener("error", () => v.replaceWith(el("p", { class: "bad small" },
    "The video does not play here (or the episode has none): ",
    el("a", { href: `/api/evaluation-episodes/${id}/files/video.mp4`, download: `episode-${id}.mp4` }, "download it"))));
  tr.after(el("tr", { class: "video-row", "data-video": String(id) }, el("td", { colspan: "8" }, v)));
}

// --- an episode's 3D view ------------------------------------------------------------------------
// The API starts a private viser view of the episode (POST /api/evaluation-episodes/{id}/viewer);
// frame k is control step k, and the video holds one picture per step at the control rate, so a
// frustum clicked in the view seeks the video to its step and the video's step is highlighted there.

const views = new Map<HTMLElement, { sid: string; timer: number }>();

function closeView3d(row: HTMLElement): void {
  const v = views.get(row);
  if (v) {
    clearTimeout(v.timer);
    fetch(`/api/viewer/${v.sid}`, { method: "DELETE", keepalive: true, headers: CSRF });
    views.delete(row);
  }
  row.remove();
}

async function toggleView3d(tr: HTMLElement, id: number, fps: number): Promise<void> {
  const next = tr.nextElementSibling as HTMLElement | null;
  if (next?.classList.contains("video-row")) next.remove();
  if (next?.classList.contains("view3d-row")) { closeView3d(next); return; }
  const info = el("p", { class: "view3d-info small muted", role: "status" }, "Starting the 3D view…");
  const frame = el("iframe", { class: "view3d-frame", title: `3D view of episode ${id}` });
  const video = el("video", { controls: "", preload: "auto", playsinline: "", muted: "",
    src: `/api/evaluation-episodes/${id}/files/video.mp4`, class: "episode-video" });
  const box = el("div", { class: "view3d", "data-state": "loading" }, frame, video, info);
  const row = el("tr", { class: "view3d-row", "data-view3d": String(id) }, el("td", { colspan: "8" }, box));
  tr.after(row);
  let view: Viewer;
  try {
    view = await api<Viewer>(`/evaluation-episodes/${id}/viewer`, { method: "POST" });
  } catch (e) {
    box.dataset.state = "unavailable";
    info.className = "view3d-info small bad";
    info.textContent = `No 3D view: ${words(e)}`;
    return;
  }
  if (!row.isConnected) { fetch(`/api/viewer/${view.id}`, { method: "DELETE", keepalive: true, headers: CSRF }); return; }
  box.dataset.sid = view.id;
  box.dataset.frustums = String(view.frustums);
  frame.src = view.url;
  let seq = view.seq, shown = -1;
  const stepOf = () => Math.max(0, Math.floor(video.currentTime * fps + 1e-6));
  const say = () => {
    info.textContent = `${view.frustums} steps in 3D · ${view.clients > 0 ? "connected" : "connecting…"}`
      + ` · step ${stepOf()} · click a frustum to see its step in the video; the video's step is highlighted in the view`;
  };
  const follow = async () => {  // the video moved: highlight its step in the view
    const k = stepOf();
    if (k === shown) return;
    shown = k;
    box.dataset.step = String(k);
    try { view = await api<Viewer>(`/viewer/${view.id}/select`, { method: "POST", body: JSON.stringify({ frame: k }) }); seq = view.seq; }
    catch { /* the view closed; the poll says so */ }
    say();
  };
  video.addEventListener("seeked", follow);
  video.addEventListener("timeupdate", follow);
  const poll = async () => {
    if (!row.isConnected) return;
    if (!document.hidden) {
      try {
        view = await api<Viewer>(`/viewer/${view.id}`);
        box.dataset.state = view.clients > 0 ? "connected" : "waiting";
        box.dataset.selected = view.selected == null ? "" : String(view.selected);
        if (view.seq !== seq) {
          seq = view.seq;
          if (view.selected_by === "viewer" && view.selected != null) {  // a frustum was clicked
            shown = view.selected;
            box.dataset.step = String(view.selected);
            video.pause();
            video.currentTime = (view.selected + 0.5) / fps;
          }
        }
        say();
      } catch (e) {
        box.dataset.state = "closed";
        info.textContent = `The 3D view closed (${words(e)}): press 3D again.`;
        return;
      }
    }
    const v = views.get(row);
    if (v) v.timer = window.setTimeout(poll, VIEWER_POLL_MS);
  };
  views.set(row, { sid: view.id, timer: window.setTimeout(poll, VIEWER_POLL_MS) });
  say();
}

window.addEventListener("pagehide", () => { for (const row of [...views.keys()]) closeView3d(row); });

async function mark(tr: HTMLElement, id: number, success: boolean, note: string): Promise<void> {
  const msg = tr.querySelector<HTMLElement>(".mark-msg")!;
  msg.className = "mark-msg small";
  msg.textContent = "saving…";
  try {
    const e = await api<Episode>(`/evaluation-episodes/${id}/mark`, { method: "POST", body: JSON.stringify({ success, note }) });
    fillRow(tr, e);
    msg.textContent = success ? "marked a success" : "marked a failure";
    const jc = e.job_id != null ? jobCards.get(e.job_id) : undefined;
    if (jc) { jc.finalEpisodes = false; await loadEpisodes(jc); }
  } catch (err) {
    msg.className = "mark-msg small bad";
    msg.textContent = words(err);
  }
}

async function loadEpisodes(jc: JobCard): Promise<void> {
  if (jc.loading) return;
  jc.loading = true;
  const card = jc.card, note = card.querySelector<HTMLElement>(".episodes-msg")!;
  try {
    const done = FINISHED.has(jc.job.status);
    const s = await api<Episodes>(`/jobs/${jc.job.id}/episodes`);
    const rate = card.querySelector<HTMLElement>(".rate")!;
    rate.dataset.successes = String(s.successes);
    rate.dataset.judged = String(s.judged);
    rate.replaceChildren(rateBar({ count: s.successes, n: s.judged, rate: s.success_rate, ci95: s.ci95 }), el("p", { class: "rate-text small" }, rateText(s)));
    const body = card.querySelector("tbody")!;
    for (const e of s.items) {
      let tr = jc.rows.get(e.id);
      if (!tr) { tr = episodeRow(e, Number(jc.job.params.rate_hz) || 10); jc.rows.set(e.id, tr); body.append(tr); }
      fillRow(tr, e);
    }
    card.querySelector<HTMLElement>(".episodes-box summary")!.textContent =
      `Episodes (${s.episodes}${s.judged ? `, ${pct(s.success_rate)} success` : ""})`;
    note.textContent = s.items.length ? "Mark each episode a success, or a failure with its reason: the rate counts the verdicts." : "";
    jc.finalEpisodes = done;
  } catch (e) {
    note.textContent = `Could not load the episodes: ${words(e)}`;
  } finally {
    jc.loading = false;
  }
}

async function loadJobs(): Promise<void> {
  let page: { items: Job[]; total: number };
  try {
    page = await api<{ items: Job[]; total: number }>("/jobs?kind=deploy_policy&limit=20");
  } catch (e) {
    $("jobs-note").textContent = `Could not list the deployments: ${words(e)}`;
    return;
  }
  const newest = page.items[0]?.id;
  for (const job of page.items) {
    let jc = jobCards.get(job.id);
    if (!jc) {
      if (job.id === newest && !jobCards.size) openJobs.add(job.id);
      jc = jobCard(job);
      jobCards.set(job.id, jc);
    }
    if (jc.job.status !== job.status) jc.finalEpisodes = false;
    jc.job = job;
    updateJob(jc);
    const open = (jc.card.querySelector(".episodes-box") as HTMLDetailsElement).open;
    if (open && !jc.finalEpisodes) await loadEpisodes(jc);
  }
  const box = $("jobs"), order = page.items.map((j) => jobCards.get(j.id)!.card);
  if (order.some((c, i) => box.children[i] !== c) || box.children.length !== order.length) box.replaceChildren(...order);
  const active = page.items.filter((j) => !FINISHED.has(j.status)).length;
  $("jobs-note").textContent = page.total
    ? `${active} running or queued · ${page.total} deployment${page.total === 1 ? "" : "s"} in all`
    : "No deployment yet: launch one with the form.";
}

async function cancelJob(id: number): Promise<void> {
  const jc = jobCards.get(id);
  try {
    const j = await api<Job>(`/jobs/${id}/cancel`, { method: "POST" });
    if (jc) { jc.job = j; updateJob(jc); }
  } catch (e) {
    if (jc) jc.card.querySelector(".job-message")!.textContent = `Cancel refused: ${words(e)}`;
  }
}

function jobsPoll(): void {
  const next = () => window.setTimeout(jobsPoll, JOBS_POLL_MS);
  if (document.hidden) { next(); return; }
  loadJobs().finally(next);
}

// --- start --------------------------------------------------------------------------------------

async function main(): Promise<void> {
  const me = await currentUser();
  if (!me) { location.href = "/?next=" + encodeURIComponent(location.pathname + location.search); return; }
  $("who").textContent = `${me.username} (${me.role})`;
  $<HTMLFormElement>("register").addEventListener("submit", register);
  $<HTMLFormElement>("deploy").addEventListener("submit", deploy);
  $("deploy").addEventListener("focusin", (e) => {
    if ((e.target as HTMLElement).getAttribute("name") === "policy_version") loadPolicies();
  });
  await loadRobots();
  window.setTimeout(robotPoll, ROBOT_POLL_MS);
  await loadPolicies();
  await loadJobs();
  window.setTimeout(jobsPoll, JOBS_POLL_MS);
}

main();
