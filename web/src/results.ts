// The results page (admins): every deployment that ran, as the paper's table — a policy's recipe
// and offline BC-MSE beside its closed-loop success and partial success with Wilson 95 % intervals
// (GET /api/evaluations), with how the failed episodes failed (core.evaluation.failure_mode, from
// the simulator's milestones) — and two charts: success against the share of training data, one line
// per recipe (model, augmentations, robot), and success against offline BC-MSE.
import { api, currentUser, el, problemText } from "./lib/api";
import { $, fmtDate } from "./lib/ml";
import { Milestone, pct, Rate, rateBar, rateChart, RateSeries } from "./lib/rates";
import { fmt3 } from "./lib/study";

interface PolicyRow {
  version: number | null; deleted?: boolean; status?: string; model?: string; dataset_id?: number | null;
  augmentations?: string[]; fraction?: number; steps?: number | null; chunk?: number; offline_split?: string | null;
  bc_mse?: number | null; bc_mse_ci95?: [number, number] | null; random_bc_mse?: number | null; random_ratio?: number | null;
}
interface Row {
  job_id: number; status: string; created_at: string; task: string; split: string; policy: PolicyRow;
  ensemble_with?: number[]; test_crops?: number;
  robot: { id: number; name: string; driver: string } | null;
  episodes: number; judged: number; successes: number; success_rate: number; ci95: [number, number];
  outcomes: Record<string, number>; milestone: Milestone | null; failure_modes: Record<string, number>;
}
interface Results { items: Row[]; milestones: Record<string, string>; }

const task = $<HTMLSelectElement>("task");
const wanted = new URLSearchParams(location.search).get("task");
if (wanted === "push" || wanted === "stack") task.value = wanted;

const success = (r: Row): Rate => ({ count: r.successes, n: r.judged, rate: r.success_rate, ci95: r.ci95 });
const partial = (m: Milestone): Rate => ({ count: m.count, n: m.judged, rate: m.rate, ci95: m.ci95 });
const augText = (p: PolicyRow) => (p.augmentations?.length ? p.augmentations.join(" + ") : "naive");
const members = (r: Row) => 1 + (r.ensemble_with?.length ?? 0);
const recipe = (r: Row) => `${r.policy.model ?? "?"} · ${augText(r.policy)} · ${r.robot?.driver ?? "robot gone"}` +
  (members(r) > 1 ? ` · ensemble of ${members(r)}` : "") + ((r.test_crops ?? 1) > 1 ? ` · ${r.test_crops} test crops` : "");
const versions = (r: Row) => [r.policy.version, ...(r.ensemble_with ?? [])].map((v) => `v${v}`).join(" + ");

function rateCell(cls: string, rate: Rate | null, what: string): HTMLElement {
  if (!rate || !rate.n) return el("td", { class: cls }, rate ? "none judged yet" : "—");
  return el("td", { class: cls, "data-count": String(rate.count), "data-n": String(rate.n) },
    el("span", { class: "rate-figure" }, `${rate.count}/${rate.n} = ${pct(rate.rate)} [${pct(rate.ci95[0])}, ${pct(rate.ci95[1])}]`),
    rateBar(rate, what, cls === "milestone" ? "fill partial" : "fill"));
}

function row(r: Row, milestoneName: string): HTMLElement {
  const p = r.policy;
  const alone = members(r) > 1 ? ` (v${p.version} alone)` : "";  // the ensemble itself was never scored offline
  const bc = p.bc_mse == null ? "—"
    : `${fmt3(p.bc_mse)}${p.bc_mse_ci95 ? ` [${fmt3(p.bc_mse_ci95[0])}, ${fmt3(p.bc_mse_ci95[1])}]` : ""}${alone}`;
  const ends = Object.entries(r.outcomes).sort((a, b) => b[1] - a[1]).map(([k, n]) => `${k} ${n}`).join(", ");
  return el("tr", { "data-job": String(r.job_id), "data-version": String(p.version ?? "") },
    el("td", { class: "job" }, el("a", { href: `/jobs.html?id=${r.job_id}`, title: "the job: its logs and parameters" }, `#${r.job_id}`),
      el("div", { class: "small muted" }, `${r.status} · ${fmtDate(r.created_at)}`)),
    el("td", { class: "version", title: members(r) > 1 ? "an ensemble: the versions' mean action each step" : "" },
      versions(r) + (p.deleted ? " (deleted)" : "")),
    el("td", { class: "model" }, `${p.model ?? "—"}${p.chunk && p.chunk > 1 ? ` (chunk ${p.chunk})` : ""}`),
    el("td", { class: "augs" }, p.deleted ? "—" : augText(p)),
    el("td", { class: "fraction" }, p.fraction == null ? "—" : pct(p.fraction)),
    el("td", { class: "robot" }, r.robot ? `${r.robot.name} (${r.robot.driver})` : "—"),
    el("td", { class: "split" }, r.split),
    el("td", { class: "episodes" }, String(r.episodes)),
    rateCell("milestone", r.milestone ? partial(r.milestone) : null, milestoneName),
    rateCell("success", success(r), "success rate"),
    el("td", { class: "bc-mse" }, bc),
    el("td", { class: "ratio" }, p.random_ratio == null ? "—" : `${p.random_ratio.toFixed(1)}×${alone}`),
    el("td", { class: "ends small" }, ends),
    el("td", { class: "modes small" }, ...Object.entries(r.failure_modes).filter(([m]) => m !== "success")
      .map(([m, n]) => el("div", { "data-mode": m, "data-count": String(n) }, `${m}: ${n}`))));
}

/** Each row's success at ``x(row)`` (rows without one left out), one series per recipe. */
function byRecipe(rows: Row[], x: (r: Row) => number | null | undefined): RateSeries[] {
  const series = new Map<string, RateSeries>();
  for (const r of rows) {
    const at = x(r);
    if (at == null) continue;
    const s = series.get(recipe(r)) ?? { name: recipe(r), points: [] };
    s.points.push({ x: at, rate: success(r), label: `${versions(r)} (deployment #${r.job_id})` });
    series.set(recipe(r), s);
  }
  return [...series.values()];
}

function charts(rows: Row[]): void {
  const held = rows.filter((r) => r.split === "heldout" && r.judged);
  const fraction = rateChart(byRecipe(held, (r) => r.policy.fraction), { xLabel: "training data, % of the training split",
    xFormat: pct, log: true, lines: true, cls: "results-fraction-chart" });
  // an ensemble has no offline error of its own: it stays off the BC-MSE chart
  const bc = rateChart(byRecipe(held, (r) => (members(r) > 1 ? null : r.policy.bc_mse)), { xLabel: "BC-MSE, held-out split (lower is better)",
    xFormat: fmt3, log: true, cls: "results-offline-chart" });
  document.querySelector(".results-fraction .chart-box")!.replaceChildren(fraction.chart, fraction.legend);
  document.querySelector(".results-offline .chart-box")!.replaceChildren(bc.chart, bc.legend);
}

async function load(): Promise<void> {
  const note = $("results-note");
  try {
    const res = await api<Results>(`/evaluations?task=${task.value}`);
    const name = res.milestones[task.value] ?? "partial";
    document.querySelector(".milestone-head")!.textContent = `Partial: ${name}`;
    $("results").querySelector("tbody")!.replaceChildren(...res.items.map((r) => row(r, name)));
    charts(res.items);
    note.textContent = res.items.length
      ? `${res.items.length} deployment${res.items.length === 1 ? "" : "s"} of ${task.value} policies.`
      : `No ${task.value} policy has been deployed yet.`;
    document.body.dataset.rows = String(res.items.length);
  } catch (e) {
    note.textContent = problemText(e);
  }
}

task.addEventListener("change", () => {
  history.replaceState(null, "", `?task=${task.value}`);
  void load();
});

void (async () => {
  const me = await currentUser();
  if (!me) { location.href = `/?next=${encodeURIComponent(location.pathname + location.search)}`; return; }
  await load();
})();
