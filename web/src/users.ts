// The users page (admins): create accounts, change roles, deactivate, reset passwords, and issue or
// revoke API tokens (server/api/routes/users.py).
import { api, ApiError, currentUser, el, Page, problemText, User } from "./lib/api";
import { $, fmtDate } from "./lib/ml";

interface Listed extends User { is_active: boolean; created_at: string; api_tokens: number; sessions: number; }
interface Token { id: number; name: string; created_at: string; last_used_at: string | null; revoked_at: string | null; }

const ROLES: User["role"][] = ["demonstrator", "annotator", "admin"];
let me: User;
const open = new Set<number>(); // users whose tokens are shown

function say(id: string, text: string, ok = true): void {
  const p = $(id);
  p.textContent = text;
  p.className = ok ? "ok" : "error";
}

const plural = (n: number, word: string) => `${n} ${word}${n === 1 ? "" : "s"}`;

async function act(what: () => Promise<string>): Promise<void> {
  try {
    const done = await what();
    await load();
    say("users-msg", done);
  } catch (e) {
    say("users-msg", problemText(e), false);
  }
}

function roleSelect(u: Listed): HTMLSelectElement {
  const s = el("select", { "aria-label": `role of ${u.username}`, class: "role" });
  for (const r of ROLES) s.append(el("option", { value: r }, r));
  s.value = u.role;
  s.addEventListener("change", () => act(async () => {
    await api(`/users/${u.id}`, { method: "PATCH", body: JSON.stringify({ role: s.value }) });
    return `${u.username} is now ${/^[aeiou]/.test(s.value) ? "an" : "a"} ${s.value}.`;
  }));
  return s;
}

function button(text: string, cls: string, onClick: () => void): HTMLButtonElement {
  const b = el("button", { type: "button", class: `small-btn ${cls}` }, text);
  b.addEventListener("click", onClick);
  return b;
}

function resetForm(u: Listed): HTMLFormElement {
  const input = el("input", { type: "password", minlength: "8", maxlength: "1024", autocomplete: "new-password",
    placeholder: "new password", "aria-label": `new password for ${u.username}` });
  const f = el("form", { class: "inline-form reset", novalidate: "" }, input, el("button", { type: "submit", class: "small-btn" }, "Reset password"));
  f.addEventListener("submit", (ev) => {
    ev.preventDefault();
    act(async () => {
      await api(`/users/${u.id}`, { method: "PATCH", body: JSON.stringify({ password: input.value }) });
      return `${u.username}'s password is reset; their sessions and tokens have ended.`;
    });
  });
  return f;
}

async function tokensRow(u: Listed): Promise<HTMLTableRowElement> {
  const tokens = await api<Token[]>(`/users/${u.id}/tokens`);
  const list = el("ul", { class: "tokens" });
  for (const t of tokens) {
    const li = el("li", { "data-token": String(t.id) },
      `${t.name || "(no name)"} · made ${fmtDate(t.created_at)} · ${t.last_used_at ? `last used ${fmtDate(t.last_used_at)}` : "never used"}`);
    if (t.revoked_at) li.append(el("span", { class: "badge" }, `revoked ${fmtDate(t.revoked_at)}`));
    else li.append(" ", button("Revoke", "quiet", () => act(async () => {
      await api(`/users/${u.id}/tokens/${t.id}`, { method: "DELETE" });
      return `Token “${t.name}” of ${u.username} is revoked.`;
    })));
    list.append(li);
  }
  if (!tokens.length) list.append(el("li", {}, "No API tokens."));
  const name = el("input", { maxlength: "100", placeholder: "what the token is for", "aria-label": `token name for ${u.username}` });
  const issue = el("form", { class: "inline-form issue" }, name, el("button", { type: "submit", class: "small-btn" }, "Issue a token"));
  const secret = el("p", { class: "secret", role: "status" });
  issue.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    try {
      const t = await api<Token & { token: string }>(`/users/${u.id}/tokens`, { method: "POST", body: JSON.stringify({ name: name.value }) });
      await load();
      // after load(), which redraws the rows: the secret goes into the new row
      const here = document.querySelector(`tr.tokens-row[data-user="${u.id}"] .secret`);
      if (here) here.replaceChildren(`API token for ${u.username}, shown only now — send it as “Authorization: Bearer …”: `,
        el("code", {}, t.token));
    } catch (e) { secret.textContent = problemText(e); secret.className = "secret error"; }
  });
  const cell = el("td", { colspan: "5" }, el("h3", {}, `API tokens of ${u.username}`), list, issue, secret);
  if (u.id !== me.id) {
    cell.append(button("End all sessions and revoke all tokens", "discard", () => act(async () => {
      const r = await api<{ revoked: number }>(`/users/${u.id}/tokens`, { method: "DELETE" });
      return `${plural(r.revoked, "session or token")} of ${u.username} ended.`;
    })));
  }
  return el("tr", { class: "tokens-row", "data-user": String(u.id) }, cell);
}

async function row(u: Listed): Promise<HTMLTableRowElement[]> {
  const self = u.id === me.id;
  const active = button(u.is_active ? "Deactivate" : "Activate", "quiet", () => act(async () => {
    await api(`/users/${u.id}`, { method: "PATCH", body: JSON.stringify({ is_active: !u.is_active }) });
    return `${u.username} is ${u.is_active ? "deactivated: they can no longer log in or use tokens" : "active again"}.`;
  }));
  if (self) active.disabled = true;
  const toggle = button(open.has(u.id) ? "Hide tokens" : "Tokens…", "quiet", () => {
    if (open.has(u.id)) open.delete(u.id); else open.add(u.id);
    load();
  });
  const tr = el("tr", { "data-user": String(u.id) },
    el("td", {}, el("strong", {}, u.username), self ? " (you)" : "", el("br"), el("span", { class: "muted" }, `#${u.id} · since ${fmtDate(u.created_at)}`)),
    el("td", {}, self ? u.role : roleSelect(u)),
    el("td", {}, u.is_active ? "active" : el("span", { class: "badge" }, "deactivated"), " ", active),
    el("td", {}, `${plural(u.api_tokens, "API token")}, ${plural(u.sessions, "session")}`),
    el("td", { class: "user-actions" }, resetForm(u), toggle));
  return open.has(u.id) ? [tr, await tokensRow(u)] : [tr];
}

async function load(): Promise<void> {
  const page = await api<Page<Listed>>("/users?limit=500");
  const rows = (await Promise.all(page.items.map(row))).flat();
  $("users").querySelector("tbody")!.replaceChildren(...rows);
}

$("create").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const form = ev.target as HTMLFormElement;
  const f = new FormData(form);
  const username = String(f.get("username") ?? "").trim();
  if (!username) { say("create-msg", "Give the user a name.", false); return; }
  const body: Record<string, unknown> = { username, role: f.get("role") };
  if (f.get("password")) body.password = String(f.get("password"));
  try {
    await api("/users", { method: "POST", body: JSON.stringify(body) });
    say("create-msg", `Created ${username} (${body.role}).${body.password ? "" : " Without a password they need a token: Tokens… in the list."}`);
    form.reset();
    await load();
  } catch (e) {
    const invalid = e instanceof ApiError && e.status === 422 && e.message.startsWith("[");
    say("create-msg", invalid ? `A username has 1–64 letters, digits and . _ @ -; a password has 8 characters or more (${problemText(e)}).`
      : problemText(e), false);
  }
});

async function main(): Promise<void> {
  const who = await currentUser();
  if (!who) { location.href = "/?next=" + encodeURIComponent(location.pathname); return; }
  me = who;
  await load().catch((e) => say("users-msg", (e as Error).message, false));
}

main();
