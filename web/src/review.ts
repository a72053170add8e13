// The review dashboard: the demo list (filters, sort, server-side pagination), the queue, and
// review statistics for admins.
import { api, ApiError, currentUser, Demo, el, Page, QualityFlag, STATUS_TEXT } from "./lib/api";

const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;
const LIMIT = 25;
// the quality flags' registry (core/flags.py), served by the API
let FLAGS: QualityFlag[] = [];
const flagInfo = (name: string) => FLAGS.find((f) => f.name === name);
let sort = "created", order: "asc" | "desc" = "desc", offset = 0;
// the table's column names, read from its header (the cards on a phone label their lines with them)
let COLUMNS: string[] = [];

function query(): string {
  const f = new FormData($<HTMLFormElement>("filters"));
  const p = new URLSearchParams({ sort, order, limit: String(LIMIT), offset: String(offset) });
  for (const [k, v] of f.entries()) if (v) p.set(k, String(v));
  return p.toString();
}

async function load(): Promise<void> {
  const page = await api<Page<Demo>>(`/demos?${query()}`);
  const rows = page.items.map((d) => {
    const m = d.quality.metrics ?? {};
    const flags = (d.quality.flags ?? []).map((f) => el("span", { class: "flag", "data-flag": f.flag, title: `${f.reason}. ${flagInfo(f.flag)?.why ?? ""}` },
      flagInfo(f.flag)?.title ?? f.flag));
    // each cell carries its column's name: on a phone the rows become cards of labelled lines
    const cells: (string | HTMLElement)[][] = [
      [el("a", { href: `/demo.html?id=${d.id}` }, `#${d.id}`)],
      [el("span", { class: "badge" }, STATUS_TEXT[d.status] ?? d.status), d.claimed_by_id ? el("span", { class: "muted" }, " · in review") : ""],
      [d.task], [d.scene || "—"], [d.owner], flags.length ? flags : ["—"],
      [m.registered_ratio != null ? `${Math.round(100 * Number(m.registered_ratio))} %` : "—"],
      [m.reprojection_px != null ? `${Number(m.reprojection_px).toFixed(2)} px` : "—"],
      [m.duration_s != null ? `${Number(m.duration_s).toFixed(1)} s` : "—"],
      [new Date(d.created_at).toLocaleString()]];
    const tr = el("tr", { "data-demo": String(d.id), class: d.status, tabindex: "0" },
      ...cells.map((c, k) => el("td", { "data-label": COLUMNS[k] }, ...c)));
    tr.addEventListener("click", (ev) => { if (!(ev.target instanceof HTMLAnchorElement)) location.href = `/demo.html?id=${d.id}`; });
    return tr;
  });
  $("demos").querySelector("tbody")!.replaceChildren(...(rows.length ? rows : [el("tr", {}, el("td", { colspan: "10" }, "No demonstrations match."))]));
  $("page-info").textContent = page.total ? `${offset + 1}–${offset + page.items.length} of ${page.total}` : "";
  $<HTMLButtonElement>("prev").disabled = offset === 0;
  $<HTMLButtonElement>("next").disabled = offset + LIMIT >= page.total;
  for (const th of $("demos").querySelectorAll<HTMLElement>("th[data-sort]"))
    th.dataset.active = th.dataset.sort === sort ? order : "";
  $<HTMLSelectElement>("sort-select").value = `${sort} ${order}`;
}

const SORT_WORDS: Record<string, [string, string]> = {
  id: ["highest first", "lowest first"], created: ["newest first", "oldest first"], flags: ["most first", "fewest first"] };

/** Sorting without the table's header (hidden on a phone): one list of column and direction. */
function installSortSelect(): void {
  const sel = $<HTMLSelectElement>("sort-select");
  for (const th of document.querySelectorAll<HTMLElement>("#demos th[data-sort]")) {
    const name = th.textContent!.trim(), key = th.dataset.sort!;
    const [down, up] = SORT_WORDS[key] ?? ["Z–A", "A–Z"];
    sel.append(el("option", { value: `${key} desc` }, `${name}: ${down}`), el("option", { value: `${key} asc` }, `${name}: ${up}`));
  }
  sel.addEventListener("change", () => {
    const [k, o] = sel.value.split(" ");
    sort = k; order = o === "asc" ? "asc" : "desc"; offset = 0; load();
  });
}

async function loadQueue(): Promise<void> {
  const q = await api<{ needs_review: number; flagged: number; in_review: number }>("/review/queue");
  $("queue").textContent = `${q.needs_review} waiting for review (${q.flagged} flagged, shown first), ${q.in_review} being reviewed now.`;
}

async function startReview(): Promise<void> {
  const r = await api<{ demo: Demo | null; queue: Record<string, number> }>("/review/next", { method: "POST", body: "{}" });
  if (r.demo) location.href = `/demo.html?id=${r.demo.id}&queue=1`;
  else $("queue").textContent = "Nothing is waiting for review.";
}

function bar(rate: number | null): HTMLElement {
  const pct = rate == null ? 0 : Math.round(100 * rate);
  return el("span", { class: "rate" }, el("span", { class: "rate-fill", style: `width:${pct}%` }), rate == null ? "—" : `${pct} %`);
}

type Rate = { reviews: number; discarded: number; discard_rate: number | null; median_seconds: number | null };
async function loadStats(): Promise<void> {
  const s = await api<{ overall: Rate; by_flag: Record<string, Rate>; by_reason: Record<string, number>;
    by_reviewer: (Rate & { username: string })[]; queue: Record<string, number> }>("/review/stats");
  // reasons in words (GET /api/review/reasons maps each code to what it means)
  const reasons = await api<Record<string, string>>("/review/reasons").catch(() => ({} as Record<string, string>));
  const secs = (r: Rate) => r.median_seconds == null ? "—" : `${r.median_seconds.toFixed(0)} s`;
  const table = (head: string[], rows: (string | HTMLElement)[][]) => el("table", { class: "stats" },
    el("thead", {}, el("tr", {}, ...head.map((h) => el("th", {}, h)))),
    el("tbody", {}, ...rows.map((r) => el("tr", {}, ...r.map((c) => el("td", {}, c))))));
  $("stats-body").replaceChildren(
    el("p", {}, `${s.overall.reviews} demos judged, ${s.overall.discarded} discarded · median time per review ${secs(s.overall)}`),
    el("h3", {}, "Discard rate by flag"),
    table(["flag", "judged", "discard rate"], Object.entries(s.by_flag).map(([f, r]) => [f, String(r.reviews), bar(r.discard_rate)])),
    el("h3", {}, "By annotator"),
    table(["annotator", "verdicts", "discard rate", "median time"], s.by_reviewer.map((r) => [r.username, String(r.reviews), bar(r.discard_rate), secs(r)])),
    el("h3", {}, "Discard reasons"),
    table(["reason", "demos"], Object.entries(s.by_reason).map(([k, n]) => [reasons[k] ?? k, String(n)])));
  $("stats").hidden = false;
}

async function main(): Promise<void> {
  const me = await currentUser();
  if (!me) { location.href = "/?next=" + encodeURIComponent(location.pathname); return; }
  $("who").textContent = `${me.username} (${me.role})`;
  const flagSel = $<HTMLSelectElement>("flag-filter");
  FLAGS = await api<QualityFlag[]>("/review/flags");
  for (const f of FLAGS) flagSel.append(el("option", { value: f.name, title: f.why }, f.title));
  COLUMNS = [...document.querySelectorAll<HTMLElement>("#demos thead th")].map((th) => th.textContent!.trim());
  installSortSelect();
  $("filters").addEventListener("change", () => { offset = 0; load(); });
  $("filters").addEventListener("submit", (e) => { e.preventDefault(); offset = 0; load(); });
  for (const th of document.querySelectorAll<HTMLElement>("th[data-sort]")) {
    th.addEventListener("click", () => {
      if (sort === th.dataset.sort) order = order === "asc" ? "desc" : "asc";
      else { sort = th.dataset.sort!; order = "desc"; }
      offset = 0; load();
    });
  }
  $("prev").addEventListener("click", () => { offset = Math.max(0, offset - LIMIT); load(); });
  $("next").addEventListener("click", () => { offset += LIMIT; load(); });
  $("start").addEventListener("click", startReview);
  document.addEventListener("keydown", (e) => {
    if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
    if (e.key === "n" || e.key === "N") startReview();
  });
  try {
    await Promise.all([load(), loadQueue()]);
    if (me.role === "admin") await loadStats();
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) location.href = "/?next=" + encodeURIComponent(location.pathname);
    else $("queue").textContent = String(e);
  }
}

main();
