// The start page: log in, then links to the pages of one's role, and service health.
import { api, currentUser, User } from "./lib/api";
import { pagesFor, renderHeader } from "./lib/nav";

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
  renderHeader(me);
  if (!me) return;
  $("pages").replaceChildren(...pagesFor(me.role).map((p) => {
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
show();
