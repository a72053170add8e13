// The phone-first upload page: record or pick a video, send it with tus (resumable across
// dropped connections and page reloads), then follow the demo through the pipeline.
import * as tus from "tus-js-client";
import { api, ApiError, currentUser, Demo, el, Page, STATUS_TEXT } from "./lib/api";
import { renderStages } from "./lib/stages";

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

// Poll the demo until the pipeline is done with it: a bar per stage. ``again``: the bytes were
// uploaded before, so this is that earlier demo, said as such (not as if it were new).
async function follow(demoId: number, again = false): Promise<void> {
  const which = again ? `This video was uploaded before: it is demo ${demoId}` : `Demo ${demoId}`;
  const is = again ? "," : " is";
  for (;;) {
    let d: Demo;
    try { d = await api<Demo>(`/demos/${demoId}`); } catch { await sleep(3000); continue; }
    renderStages($("stages"), d.stages ?? []);
    if (d.status === "rejected" || d.status === "failed") { say(`${which}: ${d.failure_reason}`, "error"); break; }
    if (d.status !== "processing" && d.status !== "uploaded") {
      say(`${which}${is} ${STATUS_TEXT[d.status] ?? d.status}${explain(d)}.`, again || d.status === "discarded" ? "info" : "ok");
      break;
    }
    say(`${which}${again ? ", still" : " is"} processing…`);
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
  if (!f.get("task")) { say("Choose the task you demonstrated.", "error"); $("task").focus(); return; }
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
      const up = current?.url ? await uploadOf(current.url) : null;
      $<HTMLFormElement>("upload-form").reset(); // the next demonstration starts from a clean form
      if (!up?.demo_id) { say("Uploaded.", "ok"); return; }
      const demo = await api<Demo>(`/demos/${up.demo_id}`).catch(() => null);
      // a new demo is made when its last byte arrives, after its upload began; an older one is this
      // owner's earlier upload of the same bytes
      const again = !!demo && Date.parse(demo.created_at) < Date.parse(up.created_at);
      if (!again) say(`Uploaded as demo ${up.demo_id}.`, "ok");
      follow(up.demo_id, again);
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

async function uploadOf(url: string): Promise<{ demo_id: number | null; created_at: string } | null> {
  try {
    return await api<{ demo_id: number | null; created_at: string }>(`/uploads/${url.split("/").pop()}`);
  } catch { return null; }
}

let reasons: Record<string, string> = {};

// What the demonstrator should learn from each demo beside its state (the badge says
// "discarded"): why it was discarded, in the reviewer's words.
function explain(d: Demo): string {
  if (d.status === "discarded" && d.verdict) {
    const why = reasons[d.verdict.reason] ?? d.verdict.reason;
    return ` — ${why}${d.verdict.comment ? ` (“${d.verdict.comment}”)` : ""}`;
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
