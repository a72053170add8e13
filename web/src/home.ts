// The start page: log in, then links to the pages of one's role, and service health.
import { api, currentUser, User } from "./lib/api";

const $ = (id: string) => document.getElementById(id)!;

// Where to go after logging in: only a path of this site. "//evil.example" and "/\\evil.example"
// start with "/" too, but browsers read them as another host; resolving the URL and comparing
// origins catches every such spelling.
export function safeNext(next: string | null): string | null {
  if (!next || !next.startsWith("/") || next.startsWith("//") || next.includes("\\")) return null;
  let url: URL;
  try {
    url = new URL(next, location.origin);
  } catch {
    return null;
  }
  if (url.origin !== location.origin) return null;
  return url.pathname + url.search + url.hash;
}

async function show(): Promise<void> {
  const me: User | null = await currentUser();
  $("login").hidden = !!me;
  $("home").hidden = !me;
  if (!me) return;
  $("who").textContent = me.username;
  $("role").textContent = me.role;
  const rank = RANK[me.role];
  $("pages").replaceChildren(...PAGES.filter((p) => rank >= RANK[p.role]).map((p) => {
    const row = document.createElement("p");
    const a = document.createElement("a");
    a.href = p.href;
    a.textContent = p.title;
    row.append(a, ` — ${p.what}`);
    return row;
  }));
  try {
    // 503 still carries the report: which part is down
    const h = (await (await fetch("/api/health", { credentials: "same-origin" })).json()) as Health;
    $("health").textContent = healthInWords(h);
    $("health").className = h.status === "ok" ? "ok" : "bad";
  } catch (e) {
    $("health").textContent = `The service does not answer: ${(e as Error).message}`;
    $("health").className = "bad";
  }
}

interface Check { ok: boolean; detail: string }
interface Health { status: string; database: Check; broker: Check; storage: Check; workers: Check;
  live_workers: { hostname: string; queues: string[] }[] }

const RANK: Record<User["role"], number> = { demonstrator: 0, annotator: 1, admin: 2 };
// the pages of each role, in the order people use them
const PAGES: { href: string; title: string; what: string; role: User["role"] }[] = [
  { href: "/upload.html", title: "Upload", what: "record or pick a video of a demonstration", role: "demonstrator" },
  { href: "/review.html", title: "Review", what: "accept or discard reconstructed demonstrations", role: "annotator" },
  { href: "/label.html", title: "Label fingertips", what: "frames for the finger detector", role: "annotator" },
  { href: "/datasets.html", title: "Datasets", what: "freeze accepted demos into a dataset", role: "admin" },
  { href: "/policies.html", title: "Policies", what: "train, compare and accept policies", role: "admin" },
  { href: "/robots.html", title: "Robots", what: "arm, deploy, watch and stop robots", role: "admin" },
];

export function healthInWords(h: Health): string {
  const down = (["database", "broker", "storage", "workers"] as const).filter((k) => !h[k].ok)
    .map((k) => `${k}: ${h[k].detail || "down"}`);
  const workers = h.live_workers.length;
  if (!down.length) return `All is running: database, broker and storage answer; ${workers} worker${workers === 1 ? "" : "s"} live.`;
  return `Not everything is running — ${down.join("; ")}.`;
}

$("login-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target as HTMLFormElement);
  try {
    await api("/auth/login", { method: "POST", body: JSON.stringify({ username: f.get("username"), password: f.get("password") }) });
    $("login-error").textContent = "";
    const next = safeNext(new URLSearchParams(location.search).get("next"));
    if (next) { location.href = next; return; }
  } catch (e) {
    $("login-error").textContent = (e as Error).message;
  }
  show();
});
($("login-send") as HTMLButtonElement).disabled = false; // a tap before this would have submitted the bare form
$("logout").addEventListener("click", async () => { await api("/auth/logout", { method: "POST" }); show(); });
show();
