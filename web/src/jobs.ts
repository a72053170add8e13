// The jobs page (admins): every job on the workers with its kind, status and progress; one job's
// logs, parameters and result; cancelling a job that has not finished (server/api/routes/jobs.py).
import { api, el, Page } from "./lib/api";
import { $, FINISHED, fmtDate, Job } from "./lib/ml";

const PER_PAGE = 25;
let offset = 0;
let selected: number | null = Number(new URLSearchParams(location.search).get("id")) || null;

function progressCell(j: Job): HTMLElement {
  const bar = el("progress", { max: "1", value: String(j.progress), "aria-label": `job ${j.id} progress` });
  return el("span", { class: "job-progress" }, bar, ` ${Math.round(100 * j.progress)} %`);
}

async function loadList(): Promise<void> {
  const q = new URLSearchParams({ limit: String(PER_PAGE), offset: String(offset) });
  const kind = ($("kind") as HTMLSelectElement).value, status = ($("status") as HTMLSelectElement).value;
  if (kind) q.set("kind", kind);
  if (status) q.set("status", status);
  const page = await api<Page<Job>>(`/jobs?${q}`);
  $("jobs").querySelector("tbody")!.replaceChildren(...page.items.map((j) => {
    const tr = el("tr", { tabindex: "0", "data-job": String(j.id), class: j.id === selected ? "selected" : "" },
      el("td", {}, `#${j.id}`), el("td", {}, j.kind), el("td", {}, el("span", { class: `badge job-${j.status}` }, j.status)),
      el("td", {}, progressCell(j)), el("td", { class: "job-message" }, j.error ? `${j.message} — ${j.error}` : j.message),
      el("td", {}, fmtDate(j.created_at)));
    const pick = () => { selected = j.id; history.replaceState(null, "", `?id=${j.id}`); refresh(); };
    tr.addEventListener("click", pick);
    tr.addEventListener("keydown", (e) => { if (e.key === "Enter") pick(); });
    return tr;
  }));
  if (!page.items.length) $("jobs").querySelector("tbody")!.replaceChildren(el("tr", {}, el("td", { colspan: "6" }, "No jobs match.")));
  const last = Math.min(offset + PER_PAGE, page.total);
  $("page-info").textContent = page.total ? `${offset + 1}–${last} of ${page.total}` : "";
  ($("prev") as HTMLButtonElement).disabled = offset === 0;
  ($("next") as HTMLButtonElement).disabled = last >= page.total;
}

async function loadDetail(): Promise<void> {
  if (selected === null) { $("detail").hidden = true; return; }
  let j: Job & { worker?: string | null };
  try {
    j = await api<Job & { worker?: string | null }>(`/jobs/${selected}`);
  } catch (e) {
    $("detail").hidden = false;
    $("detail-title").textContent = `Job ${selected}`;
    $("detail-msg").textContent = (e as Error).message;
    $("detail-msg").className = "error";
    return;
  }
  $("detail").hidden = false;
  $("detail-title").textContent = `Job ${j.id} · ${j.kind}`;
  const facts: [string, string | Node][] = [
    ["status", j.status], ["progress", progressCell(j)], ["message", j.message || "—"], ["queue", j.queue],
    ["worker", j.worker ?? "—"], ["created", fmtDate(j.created_at)], ["started", fmtDate(j.started_at)],
    ["finished", fmtDate(j.finished_at)],
  ];
  if (j.error) facts.push(["error", j.error]);
  $("detail-facts").replaceChildren(...facts.flatMap(([k, v]) => [el("dt", {}, k), el("dd", { class: k === "error" ? "error" : "" }, v)]));
  const logs = j.logs ?? [];
  $("logs").replaceChildren(...logs.map((l) => el("li", { class: `log-${l.level}` },
    el("time", {}, new Date(l.at).toLocaleTimeString()), ` ${l.level === "info" ? "" : l.level + ": "}${l.message}`)));
  if (!logs.length) $("logs").replaceChildren(el("li", { class: "muted" }, "No log lines yet."));
  $("detail-json").textContent = JSON.stringify({ params: j.params, result: j.result }, null, 2);
  ($("cancel") as HTMLButtonElement).hidden = FINISHED.has(j.status);
}

async function refresh(): Promise<void> {
  try {
    await Promise.all([loadList(), loadDetail()]);
    $("jobs-msg").textContent = "";
  } catch (e) {
    $("jobs-msg").textContent = (e as Error).message;
    $("jobs-msg").className = "error";
  }
}

$("cancel").addEventListener("click", async () => {
  if (selected === null) return;
  try {
    await api(`/jobs/${selected}/cancel`, { method: "POST" });
    $("detail-msg").textContent = `Job ${selected} is cancelled; its worker stops at its next progress report.`;
    $("detail-msg").className = "ok";
  } catch (e) {
    $("detail-msg").textContent = (e as Error).message;
    $("detail-msg").className = "error";
  }
  refresh();
});
// the kinds as the API declares them (server/models.py JobKind), not a copy of the list
fetch("/api/openapi.json").then((r) => r.json()).then((spec) => {
  for (const k of (spec?.components?.schemas?.JobKind?.enum ?? []) as string[]) $("kind").append(el("option", { value: k }, k));
}).catch(() => undefined);
$("filters").addEventListener("change", () => { offset = 0; refresh(); });
$("prev").addEventListener("click", () => { offset = Math.max(0, offset - PER_PAGE); refresh(); });
$("next").addEventListener("click", () => { offset += PER_PAGE; refresh(); });

refresh();
setInterval(() => { if (!document.hidden) refresh(); }, 3000);
