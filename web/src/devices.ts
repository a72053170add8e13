// The devices page: each device's calibration in use and its attempts; an admin or the device's own
// demonstrator uploads a video of the printed board and follows it to accepted or refused with the
// reason (server/api/routes/devices.py, docs/pipeline.md "Device calibration").
import { ApiError, api, CSRF, currentUser, el, problemText, User } from "./lib/api";
import { $, fmtDate } from "./lib/ml";

interface Calibration {
  id: number; device_id: number; status: "queued" | "running" | "accepted" | "refused" | "failed"; message: string;
  width: number | null; height: number | null; camera_model: string | null; params: number[] | null;
  rms_px: number | null; frames_examined: number | null; frames_with_board: number | null; frames_used: number | null;
  coverage: number | null; focal_std: number | null; job_id: number | null; created_at: string; finished_at: string | null;
}
interface Device {
  id: number; name: string; width: number; height: number; intrinsics: number[] | null; distortion: number[] | null;
  demonstrator: string | null; calibration: Calibration | null; created_at: string;
}

const POLL_MS = 1000;
const FINISHED = new Set(["accepted", "refused", "failed"]);
let me: User;
const opened = new Set<number>(); // devices whose attempts are shown
// each device's last calibration outcome on this page: kept across redraws of the list
const outcome = new Map<number, { text: string; ok: boolean }>();

const num = (v: number, d = 1) => v.toFixed(d);

function say(text: string, ok = true): void {
  const p = $("devices-msg");
  p.textContent = text;
  p.className = ok ? "ok" : "error";
}

/** The calibration in use, in words. */
function calibrationFacts(d: Device): HTMLElement {
  const c = d.calibration;
  const dl = el("dl", { class: "facts" });
  const row = (k: string, v: string) => dl.append(el("dt", {}, k), el("dd", {}, v));
  if (c && c.params) {
    const [fx, fy, cx, cy, ...dist] = c.params;
    row("lens", `${c.camera_model}: fx ${num(fx)}, fy ${num(fy)}, cx ${num(cx)}, cy ${num(cy)} px at ${c.width}×${c.height}`);
    row("distortion", `k1 ${num(dist[0], 4)}, k2 ${num(dist[1], 4)}, p1 ${num(dist[2], 5)}, p2 ${num(dist[3], 5)}`);
    row("fit", `reprojection error ${num(c.rms_px ?? NaN, 2)} px RMS; ${c.frames_used} frames used of ` +
      `${c.frames_with_board} showing the board (${c.frames_examined} examined); corners over ` +
      `${Math.round(100 * (c.coverage ?? 0))} % of the image`);
    row("calibrated", fmtDate(c.finished_at));
  } else if (d.intrinsics) {
    const [fx, fy, cx, cy] = d.intrinsics;
    row("lens", `given by an admin: PINHOLE fx ${num(fx)}, fy ${num(fy)}, cx ${num(cx)}, cy ${num(cy)} px, no distortion`);
  } else {
    row("lens", "not calibrated: each video is self-calibrated (SIMPLE_RADIAL)");
  }
  return dl;
}

function attemptItem(c: Calibration): HTMLElement {
  const badge = el("span", { class: `badge calibration-${c.status}` }, c.status);
  return el("li", { "data-calibration": String(c.id) }, badge, " ", el("time", {}, fmtDate(c.created_at)), " ",
    el("span", { class: "calibration-message" }, c.message || (c.status === "running" ? "calibrating…" : "waiting for a worker")));
}

async function showAttempts(d: Device, list: HTMLElement): Promise<void> {
  const items = await api<Calibration[]>(`/devices/${d.id}/calibrations`);
  list.replaceChildren(...(items.length ? items.map(attemptItem) : [el("li", { class: "muted" }, "none yet")]));
}

/** Upload the video, then follow the attempt until it is accepted or refused. */
async function calibrate(d: Device, input: HTMLInputElement, out: HTMLElement, button: HTMLButtonElement): Promise<void> {
  const file = input.files?.[0];
  if (!file) { out.textContent = "Choose a video of the board first."; out.className = "calibration-status error"; return; }
  const body = new FormData();
  body.append("file", file, file.name);
  button.disabled = true;
  outcome.delete(d.id);
  out.className = "calibration-status";
  out.textContent = `uploading ${file.name}…`;
  try {
    const res = await fetch(`/api/devices/${d.id}/calibrations`, { method: "POST", body, headers: CSRF, credentials: "same-origin" });
    const reply = await res.json().catch(() => null);
    if (!res.ok) throw new ApiError(res.status, typeof reply?.detail === "string" ? reply.detail : JSON.stringify(reply?.detail));
    let c = reply as Calibration;
    while (!FINISHED.has(c.status)) {
      out.textContent = c.status === "running" ? "calibrating on a worker…" : "waiting for a worker…";
      await new Promise((r) => setTimeout(r, POLL_MS));
      c = await api<Calibration>(`/devices/${d.id}/calibrations/${c.id}`);
    }
    outcome.set(d.id, { text: c.status === "accepted" ? `Accepted: ${c.message}` : c.message, ok: c.status === "accepted" });
    await load(false); // the calibration in use (kept when refused) and the attempts, afresh
  } catch (e) {
    out.textContent = problemText(e);
    out.className = "calibration-status error";
  } finally {
    button.disabled = false;
  }
}

function deviceCard(d: Device): HTMLElement {
  const card = el("article", { class: "device-card", "data-device": d.name });
  const who = d.demonstrator ? `demonstrator ${d.demonstrator}` : "no demonstrator assigned";
  card.append(el("h3", {}, d.name, " ", el("span", { class: "muted" }, `${d.width}×${d.height}, ${who}`)), calibrationFacts(d));
  const mayCalibrate = me.role === "admin" || d.demonstrator === me.username;
  if (mayCalibrate) {
    const input = el("input", { type: "file", accept: "video/*", name: "video", "aria-label": `calibration video for ${d.name}` });
    const button = el("button", { type: "button", class: "small-btn" }, d.calibration ? "Calibrate again" : "Calibrate");
    const out = el("p", { role: "status", class: "calibration-status" });
    const last = outcome.get(d.id);
    if (last) { out.textContent = last.text; out.classList.add(last.ok ? "ok" : "error"); }
    button.addEventListener("click", () => calibrate(d, input, out, button));
    card.append(el("div", { class: "inline-form calibrate-form" }, input, button), out);
  } else {
    card.append(el("p", { class: "muted" }, `Only an admin${d.demonstrator ? ` or ${d.demonstrator}` : ""} may calibrate it.`));
  }
  const details = el("details", { class: "attempts" });
  const list = el("ol", { class: "attempt-list" });
  details.append(el("summary", {}, "Calibration attempts"), list);
  details.open = opened.has(d.id);
  details.addEventListener("toggle", () => {
    if (details.open) { opened.add(d.id); showAttempts(d, list).catch((e) => say(problemText(e), false)); }
    else opened.delete(d.id);
  });
  if (details.open) showAttempts(d, list).catch((e) => say(problemText(e), false));
  card.append(details);
  return card;
}

async function load(clearMessage = true): Promise<void> {
  const devices = await api<Device[]>("/devices");
  const box = $("devices");
  box.replaceChildren(...(devices.length ? devices.map(deviceCard)
    : [el("p", { class: "muted" }, "No devices yet: an admin registers them (POST /api/devices).")]));
  if (clearMessage) say("");
}

async function main(): Promise<void> {
  const user = await currentUser();
  if (!user) { location.href = `/?next=${encodeURIComponent("/devices.html")}`; return; }
  me = user;
  try { await load(); } catch (e) { say(problemText(e), false); }
}

main();
