// The phone-first upload page: record or pick a video, send it with tus (resumable across
// dropped connections and page reloads), then follow the demo through the pipeline.
import * as tus from "tus-js-client";
import { api, ApiError, currentUser, Demo, el, Page, STATUS_TEXT } from "./lib/api";

const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;
const params = new URLSearchParams(location.search);
const CHUNK = Number(params.get("chunk")) || 5 * 1024 * 1024; // small enough to survive flaky mobile links
const RETRY_DELAYS = params.get("retries") === "0" ? [] : [0, 1000, 3000, 5000, 10000, 20000];

let current: tus.Upload | null = null;

function setProgress(sent: number, total: number): void {
  const bar = $<HTMLProgressElement>("progress");
  bar.max = total;
  bar.value = sent;
  const pct = total ? Math.floor((100 * sent) / total) : 0;
  $("progress-text").textContent = `${pct}% · ${(sent / 1e6).toFixed(1)} of ${(total / 1e6).toFixed(1)} MB`;
}

function say(text: string, kind: "info" | "error" | "ok" = "info"): void {
  const s = $("status");
  s.textContent = text;
  s.className = kind;
}

async function follow(demoId: number): Promise<void> {
  // Poll the demo until the pipeline is done with it; show each stage.
  for (;;) {
    let d: Demo;
    try { d = await api<Demo>(`/demos/${demoId}`); } catch { await sleep(3000); continue; }
    const stages = (d.stages ?? []).map((s) => `${s.name} ${s.status === "running" ? Math.round(100 * s.progress) + "%" : s.status}`);
    $("stages").textContent = stages.join(" → ");
    if (d.status === "rejected" || d.status === "failed") { say(`Demo ${d.id}: ${d.failure_reason}`, "error"); break; }
    if (d.status !== "processing" && d.status !== "uploaded") {
      say(`Demo ${d.id} is ${STATUS_TEXT[d.status] ?? d.status}.`, "ok");
      break;
    }
    say(`Demo ${d.id} is processing…`);
    loadMine();
    await sleep(2000);
  }
  loadMine();
}

const sleep = (ms: number) => new Promise((r) => setTimeout(r, ms));

async function start(ev: Event): Promise<void> {
  ev.preventDefault();
  const file = $<HTMLInputElement>("file").files?.[0];
  if (!file) { say("Record or choose a video first.", "error"); return; }
  const f = new FormData($<HTMLFormElement>("upload-form"));
  const metadata: Record<string, string> = {
    filename: file.name, filetype: file.type || "video/mp4",
    task: String(f.get("task")), scene: String(f.get("scene") || ""),
    objects: String(f.get("objects") || ""), notes: String(f.get("notes") || ""),
  };
  const device = String(f.get("device") || "");
  if (device) metadata.device = device;
  $<HTMLButtonElement>("send").disabled = true;
  const upload = new tus.Upload(file, {
    endpoint: "/api/uploads",
    chunkSize: CHUNK,
    retryDelays: RETRY_DELAYS,
    metadata,
    headers: { "X-DemoAT-CSRF": "1" },
    removeFingerprintOnSuccess: true,
    onProgress: setProgress,
    onError: (err) => {
      $<HTMLButtonElement>("send").disabled = false;
      const res = (err as tus.DetailedError).originalResponse;
      let msg = err.message;
      if (res) { try { msg = JSON.parse(res.getBody()).detail; } catch { /* keep the client's message */ } }
      say(`Upload stopped: ${msg}. Press Upload to resume.`, "error");
    },
    onSuccess: async () => {
      $<HTMLButtonElement>("send").disabled = false;
      const id = current?.url ? await demoFor(current.url) : null;
      if (id === null) { say("Uploaded.", "ok"); return; }
      say(`Uploaded as demo ${id}.`, "ok");
      follow(id);
    },
  });
  current = upload;
  const previous = await upload.findPreviousUploads();
  if (previous.length) {
    upload.resumeFromPreviousUpload(previous[0]);
    say("Resuming the earlier upload of this file…");
  } else {
    say("Uploading…");
  }
  upload.start();
}

async function demoFor(url: string): Promise<number | null> {
  const id = url.split("/").pop();
  try {
    const u = await api<{ demo_id: number | null }>(`/uploads/${id}`);
    return u.demo_id;
  } catch { return null; }
}

let reasons: Record<string, string> = {};

// What the demonstrator should learn from each demo: its state, and why it was discarded.
function explain(d: Demo): string {
  if (d.status === "discarded" && d.verdict) {
    const why = reasons[d.verdict.reason] ?? d.verdict.reason;
    return ` — discarded: ${why}${d.verdict.comment ? ` (“${d.verdict.comment}”)` : ""}`;
  }
  if (d.failure_reason) return ` — ${d.failure_reason}`;
  if (d.status === "needs_review" && d.quality.flags?.length)
    return ` — the reviewer will check: ${d.quality.flags.map((f) => f.reason).join("; ")}`;
  return "";
}

async function loadMine(): Promise<void> {
  const list = $("mine");
  try {
    if (!Object.keys(reasons).length) reasons = await api<Record<string, string>>("/review/reasons").catch(() => ({}));
    const page = await api<Page<Demo>>("/demos?limit=20");
    list.replaceChildren(...page.items.map((d) => {
      return el("li", { "data-demo": String(d.id), class: d.status },
        el("strong", {}, `#${d.id} ${d.task}`), ` ${d.filename || ""} · `,
        el("span", { class: "badge" }, STATUS_TEXT[d.status] ?? d.status), explain(d));
    }));
    if (!page.items.length) list.replaceChildren(el("li", {}, "No demonstrations yet."));
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) location.href = "/?next=" + encodeURIComponent(location.pathname + location.search);
  }
}

async function loadDevices(): Promise<void> {
  try {
    const devices = await api<{ name: string }[]>("/devices");
    const sel = $<HTMLSelectElement>("device");
    for (const d of devices) sel.append(el("option", { value: d.name }, d.name));
    $("device-row").hidden = devices.length === 0;
  } catch { /* none */ }
}

async function main(): Promise<void> {
  const me = await currentUser();
  if (!me) { location.href = "/?next=" + encodeURIComponent(location.pathname + location.search); return; }
  $("upload-form").addEventListener("submit", start);
  $<HTMLButtonElement>("send").disabled = false; // until now a tap would have submitted the bare form
  $("file").addEventListener("change", () => {
    const file = $<HTMLInputElement>("file").files?.[0];
    if (file) { setProgress(0, file.size); say(`${file.name} · ${(file.size / 1e6).toFixed(1)} MB ready`); }
  });
  loadDevices();
  loadMine();
}

main();
