// A demo's pipeline stages as one bar each, with the running stage's time left
// (probe → frames → reconstruct → fingers → actions → quality; GET /api/demos/{id}).
import { el, Stage } from "./api";

const WORDS: Record<string, string> = { pending: "waiting", done: "done", failed: "failed", skipped: "skipped" };

/** "about 3 min left" from how long the stage has run and how far it got; null until it can tell. */
export function timeLeft(progress: number, startedAt: string | null | undefined, now = Date.now()): string | null {
  if (!startedAt || progress < 0.05 || progress >= 1) return null;
  const elapsed = (now - Date.parse(startedAt)) / 1000;
  if (!(elapsed > 0)) return null;
  const left = (elapsed * (1 - progress)) / progress;
  if (left < 60) return "under a minute left";
  if (left < 3600) return `about ${Math.round(left / 60)} min left`;
  return `about ${(left / 3600).toFixed(1)} h left`;
}

export function stageText(s: Stage, now = Date.now()): string {
  if (s.status === "running") {
    const eta = timeLeft(s.progress, s.started_at, now);
    return `${Math.round(100 * s.progress)} %${eta ? ` · ${eta}` : ""}`;
  }
  if (s.status === "failed" && s.error) return `failed: ${s.error}`;
  return WORDS[s.status] ?? s.status;
}

export function renderStages(box: HTMLElement, stages: Stage[]): void {
  box.replaceChildren(...stages.map((s) => {
    const value = s.status === "done" || s.status === "skipped" ? 1 : s.status === "running" ? s.progress : 0;
    return el("li", { class: `stage stage-${s.status}`, "data-stage": s.name },
      el("span", { class: "stage-name" }, s.name),
      el("progress", { max: "1", value: String(value), "aria-label": `${s.name} stage` }),
      el("span", { class: "stage-text" }, stageText(s)));
  }));
}
