// Minimal shell until the front-end app lands: login, logout, service health.
const CSRF = { "X-DemoAT-CSRF": "1" };

async function api(path, opts = {}) {
  const res = await fetch("/api" + path, { credentials: "same-origin", ...opts,
    headers: { "Content-Type": "application/json", ...CSRF, ...(opts.headers || {}) } });
  const body = res.status === 204 ? null : await res.json();
  return { ok: res.ok, status: res.status, body };
}

async function show() {
  const me = await api("/auth/me");
  document.getElementById("login").hidden = me.ok;
  document.getElementById("home").hidden = !me.ok;
  if (!me.ok) return;
  document.getElementById("who").textContent = me.body.username;
  document.getElementById("role").textContent = me.body.role;
  const h = await api("/health");
  const el = document.getElementById("health");
  el.textContent = JSON.stringify(h.body, null, 2);
  el.className = h.ok ? "ok" : "bad";
}

document.getElementById("login-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target);
  const r = await api("/auth/login", { method: "POST",
    body: JSON.stringify({ username: f.get("username"), password: f.get("password") }) });
  document.getElementById("login-error").textContent = r.ok ? "" : r.body.detail;
  show();
});
document.getElementById("logout").addEventListener("click", async () => {
  await api("/auth/logout", { method: "POST" });
  show();
});
show();
