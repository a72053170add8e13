// What the datasets and policies pages share: the API's shapes for datasets, jobs and policies,
// small formatters, and drawing an action (DESIGN.md's 10-vector) onto a frame.

export interface JobLog { at: string; level: string; message: string; }
export interface Job {
  id: number; kind: string; params: Record<string, unknown>; status: "queued" | "running" | "succeeded" | "failed" | "cancelled";
  progress: number; message: string; result: Record<string, unknown>; error: string | null; queue: string;
  created_at: string; started_at: string | null; finished_at: string | null; logs?: JobLog[];
}
export const FINISHED = new Set(["succeeded", "failed", "cancelled"]);

/** A job card's head as the job stands: data-status, the status badge, the progress bar and the
 * cancel button (both hidden once it has finished). The card holds .badge, progress and .cancel. */
export function showJobState(card: HTMLElement, job: Job): void {
  card.dataset.status = job.status;
  const badge = card.querySelector(".badge")!;
  badge.textContent = job.status; badge.className = `badge ${job.status}`;
  const bar = card.querySelector<HTMLProgressElement>("progress")!;
  bar.value = job.progress; bar.hidden = FINISHED.has(job.status);
  (card.querySelector(".cancel") as HTMLElement).hidden = FINISHED.has(job.status);
}

export interface Count { episodes: number; steps: number; }
export interface Counts {
  demos?: number; episodes?: number; steps?: number;
  by_split?: Record<string, Count>; by_scene?: Record<string, Count>; by_object?: Record<string, Count>;
}
export interface Dataset {
  id: number; version: number; name: string; task: string; status: "building" | "ready" | "failed";
  selection: Record<string, unknown>; splits: Record<string, unknown>; counts: Counts;
  content_hash: string | null; size_bytes: number | null; error: string | null; job_id: number | null; created_at: string;
}
export interface Sample { episode: string; split: string; scene: string; objects: string[]; frame: number; image: string; action: number[]; }

export interface Metric { value: number; ci95?: [number, number]; }
export interface Policy {
  version: number; status: "trained" | "accepted" | "rejected"; in_use: boolean; task: string; model: string;
  dataset_id: number | null; archive_sha256: string | null; config: Record<string, unknown>;
  metrics: Record<string, unknown>; job_id: number | null; created_at: string; accepted_at: string | null;
}
export interface Curves { train: [number, number][]; val: [number, number][]; }
export interface Predictions { dataset_id: number; episode: string; frames: string[]; predicted: number[][]; recorded: number[][]; }

export const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;

export function fmtBytes(n: number | null | undefined): string {
  if (n == null) return "—";
  const u = ["B", "kB", "MB", "GB", "TB"];
  let i = 0, v = n;
  while (v >= 1000 && i < u.length - 1) { v /= 1000; i++; }
  return `${v.toFixed(v < 10 && i ? 1 : 0)} ${u[i]}`;
}

export const fmtDate = (s: string | null | undefined) => (s ? new Date(s).toLocaleString() : "—");

export function fmtNum(v: unknown, digits = 4): string {
  return typeof v === "number" && Number.isFinite(v) ? String(Number(v.toPrecision(digits))) : "—";
}

/** ``metrics[key]`` as ``{value, ci95}`` whether stored so or as a bare number. */
export function metric(m: Record<string, unknown> | undefined, key: string): Metric | null {
  const v = m?.[key];
  if (typeof v === "number") return { value: v };
  if (v && typeof v === "object" && typeof (v as Metric).value === "number") return v as Metric;
  return null;
}

// Metrics the registry knows, in reading order, with what they are; others found are shown after.
export const METRIC_NAMES: Record<string, string> = {
  bc_mse: "BC-MSE", translation_mse: "translation MSE", rotation_mse: "rotation MSE (6D)",
  direction_error_deg: "direction error (°)", rotation_error_deg: "rotation error (°)",
  gripper_accuracy: "gripper accuracy", gripper_f1: "gripper F1", f1: "gripper F1",
};

export function gripperWord(g: number | undefined): string {
  return g == null || !Number.isFinite(g) ? "gripper ?" : g >= 0.5 ? "closed" : "open";
}

function arrowHead(ctx: CanvasRenderingContext2D, x0: number, y0: number, x1: number, y1: number, width: number): void {
  const a = Math.atan2(y1 - y0, x1 - x0), head = Math.max(8, width * 3);
  ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(x1, y1);
  ctx.lineTo(x1 - head * Math.cos(a - 0.45), y1 - head * Math.sin(a - 0.45));
  ctx.lineTo(x1 - head * Math.cos(a + 0.45), y1 - head * Math.sin(a + 0.45));
  ctx.closePath(); ctx.fill();
}

/** The translation's image-plane part as an arrow from the frame's centre (camera frame: x right, y
 * down, so Δx and Δy are the image's own axes). ``unit``: the translation drawn as 40 % of the frame's
 * shorter side (translations are normalised per trajectory, so 1 is the largest step). Forward motion
 * (Δz) has no image-plane direction: a ring at the tip grows with it (12 % of the side at ``unit``,
 * 15 % at most), solid forward, dashed back. */
export function drawTranslation(ctx: CanvasRenderingContext2D, w: number, h: number, action: number[], colour: string,
                                unit = 1): void {
  const [dx, dy, dz] = action, len = 0.4 * Math.min(w, h) / unit;
  const cx = w / 2, cy = h / 2, tx = cx + dx * len, ty = cy + dy * len;
  const width = Math.max(3, Math.min(w, h) / 70);
  ctx.save(); ctx.lineCap = "round";
  for (const [c, lw] of [["rgba(0,0,0,.55)", width + 3], [colour, width]] as const) {
    ctx.strokeStyle = ctx.fillStyle = c; ctx.lineWidth = lw;
    if (Math.hypot(tx - cx, ty - cy) > 3) arrowHead(ctx, cx, cy, tx, ty, lw);
    else { ctx.beginPath(); ctx.arc(cx, cy, lw, 0, 7); ctx.fill(); }
  }
  const r = Math.min(0.15, 0.12 * Math.abs(dz) / unit) * Math.min(w, h);
  if (r > 2) {
    ctx.strokeStyle = colour; ctx.lineWidth = 2; ctx.setLineDash(dz < 0 ? [4, 4] : []);
    ctx.beginPath(); ctx.arc(tx, ty, r, 0, 7); ctx.stroke(); ctx.setLineDash([]);
  }
  ctx.restore();
}

/** A word in a filled box at (x, y) (top-left), e.g. the gripper state. Returns its width. */
export function chip(ctx: CanvasRenderingContext2D, text: string, x: number, y: number, bg: string, size = 15): number {
  ctx.save();
  ctx.font = `bold ${size}px system-ui, sans-serif`;
  ctx.textAlign = "left";
  const w = ctx.measureText(text).width + 14;
  ctx.fillStyle = bg; ctx.fillRect(x, y, w, size + 10);
  ctx.fillStyle = "#fff"; ctx.textBaseline = "middle"; ctx.fillText(text, x + 7, y + (size + 10) / 2 + 1);
  ctx.restore();
  return w;
}

export const signed = (v: number) => (v >= 0 ? "+" : "−") + Math.abs(v).toFixed(2);

/** Load an image, resolved once it has decoded (or failed: then null). */
export function loadImage(src: string): Promise<HTMLImageElement | null> {
  return new Promise((resolve) => {
    const img = new Image();
    img.onload = () => resolve(img);
    img.onerror = () => resolve(null);
    img.src = src;
  });
}

/** Size a canvas's backing store to its CSS box at the screen's density; returns the CSS size. */
export function fitCanvas(c: HTMLCanvasElement, aspect = 1): { w: number; h: number; ctx: CanvasRenderingContext2D } {
  const dpr = window.devicePixelRatio || 1, w = c.clientWidth || 240, h = Math.round(w * aspect);
  if (c.width !== Math.round(w * dpr)) { c.width = Math.round(w * dpr); c.height = Math.round(h * dpr); }
  const ctx = c.getContext("2d")!;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { w, h, ctx };
}
