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
  try {
    const h = await api<{ status: string }>("/health");
    $("health").textContent = JSON.stringify(h, null, 2);
    $("health").className = "ok";
  } catch (e) {
    $("health").textContent = String(e);
    $("health").className = "bad";
  }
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
