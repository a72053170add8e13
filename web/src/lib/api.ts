// Calls to DemoAT's API from the pages: same-origin cookie session plus the CSRF header.
export const CSRF = { "X-DemoAT-CSRF": "1" };

export interface User { id: number; username: string; role: "demonstrator" | "annotator" | "admin"; }
export interface Stage { name: string; status: string; progress: number; error: string | null; started_at?: string | null; }
export interface Flag { flag: string; reason: string; frames: number[]; }
// one entry of the quality flags' registry (GET /api/review/flags, core/flags.py)
export interface QualityFlag { name: string; title: string; measures: string; why: string; thresholds: Record<string, number>; }
export interface Verdict { verdict: "accept" | "discard"; reason: string; comment: string; at: string; }
export interface Demo {
  id: number; owner_id: number; owner: string; task: string; scene: string; status: string; filename: string;
  failure_reason: string | null; failed_stage: string | null; created_at: string; stages?: Stage[];
  quality: { flags?: Flag[]; metrics?: Record<string, number | null> };
  flag_count: number; claimed_by_id: number | null; verdict: Verdict | null;
}
export interface Page<T> { items: T[]; total: number; }

export class ApiError extends Error {
  constructor(public status: number, message: string) { super(message); }
}

export async function api<T>(path: string, opts: RequestInit = {}): Promise<T> {
  const res = await fetch("/api" + path, {
    credentials: "same-origin", ...opts,
    headers: { "Content-Type": "application/json", ...CSRF, ...(opts.headers || {}) },
  });
  const body = res.status === 204 ? null : await res.json().catch(() => null);
  if (!res.ok) {
    const d = body && body.detail;
    throw new ApiError(res.status, typeof d === "string" ? d : JSON.stringify(d ?? res.statusText));
  }
  return body as T;
}

export async function currentUser(): Promise<User | null> {
  try { return await api<User>("/auth/me"); } catch { return null; }
}

export function el<K extends keyof HTMLElementTagNameMap>(tag: K, attrs: Record<string, string> = {},
                                                         ...children: (Node | string)[]): HTMLElementTagNameMap[K] {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  for (const c of children) e.append(c);
  return e;
}

export const STATUS_TEXT: Record<string, string> = {
  uploading: "uploading", uploaded: "uploaded", rejected: "rejected", processing: "processing",
  failed: "processing failed", needs_review: "waiting for review", accepted: "accepted", discarded: "discarded",
};

/** An error for a person: FastAPI's 422 list of problems ("body.password: …") as one line per field. */
export function problemText(e: unknown): string {
  const msg = e instanceof Error ? e.message : String(e);
  if (!(e instanceof ApiError) || e.status !== 422 || !msg.startsWith("[")) return msg;
  try {
    const items = JSON.parse(msg) as { loc?: (string | number)[]; msg?: string }[];
    return items.map((i) => `${i.loc?.[i.loc.length - 1] ?? "input"}: ${i.msg ?? "invalid"}`).join("; ");
  } catch { return msg; }
}
