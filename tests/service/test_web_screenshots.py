"""Every page at phone (390×844) and desktop (1440×900) size, as the role it is for: a PNG of each
under test-artifacts/screenshots/ (CI keeps it), and none may scroll sideways on a phone, log a
console error, miss an asset (404) or reach past this server (labs are often offline)."""

from __future__ import annotations

import time

from tests.helpers import ARTIFACTS, PHONE, login

SIZES = {"phone": PHONE, "desktop": {"viewport": {"width": 1440, "height": 900}}}
# Answers the pages are meant to get, which the browser logs as console errors all the same: the
# 403 page's own status, /api/auth/me before logging in, and /api/health's 503 while no worker runs
# (the start page says so in words).
EXPECTED = {"forbidden": "/review.html", "login": "/api/auth/me", "home": "/api/health"}
ANSWERED = "Failed to load resource: the server responded with a status of"


def expected(page_name: str, message) -> bool:
    url = (message.location or {}).get("url", "")
    want = EXPECTED.get(page_name.rsplit("-", 1)[0] if page_name != "login" else "login")
    return ANSWERED in message.text and want is not None and url.split("?")[0].endswith(want)


def pages(demo_id: int) -> dict[str, list[tuple[str, str]]]:
    """role -> (name, path) of the pages that role uses (the 403 page: one it may not open)."""
    return {
        "demonstrator": [("home", "/"), ("upload", "/upload.html"), ("forbidden", "/review.html")],
        "annotator": [("review", "/review.html"), ("demo", f"/demo.html?id={demo_id}"), ("label", "/label.html")],
        "admin": [
            ("datasets", "/datasets.html"),
            ("policies", "/policies.html"),
            ("robots", "/robots.html"),
            ("results", "/results.html"),
            ("devices", "/devices.html"),
            ("jobs", "/jobs.html"),
            ("users", "/users.html"),
            ("files", f"/files.html?demo={demo_id}"),
            ("api-docs", "/api/docs"),
        ],
    }


def test_every_page_at_phone_and_desktop_size(webgl_browser, live_server, people, processed_demo):
    out = ARTIFACTS / "screenshots"
    out.mkdir(parents=True, exist_ok=True)
    demo = processed_demo()
    problems: list[str] = []
    started = time.time()
    for role, visits in pages(demo.id).items():
        for size, options in SIZES.items():
            context = webgl_browser.new_context(**options)
            page = context.new_page()
            where = {"name": "login"}

            def note(what: str, where=where) -> None:
                problems.append(f"{where['name']}: {what}")

            page.on("pageerror", lambda e, note=note: note(f"page error {e}"))
            page.on(
                "console",
                lambda m, note=note, where=where: (
                    note(f"console error {m.text} ({(m.location or {}).get('url')})")
                    if m.type == "error" and not expected(where["name"], m)
                    else None
                ),
            )
            page.on("response", lambda r, note=note: note(f"404 {r.url}") if r.status == 404 else None)

            def offline(route, note=note):
                note(f"request outside this server: {route.request.url}")
                route.abort()

            page.route(lambda url: not url.startswith(live_server), offline)
            login(page, live_server, people[role], "/upload.html")
            for name, path in visits:
                where["name"] = f"{name}-{size}"
                resp = page.goto(f"{live_server}{path}")
                assert resp is not None and resp.status == (403 if name == "forbidden" else 200), (name, resp)
                if name == "api-docs":
                    page.wait_for_selector(".swagger-ui .info .title", timeout=30_000)
                    page.wait_for_selector(".swagger-ui .opblock", timeout=30_000)
                else:
                    page.wait_for_selector("header nav.site-nav a", timeout=30_000)
                    assert people[role].username in page.inner_text("header .account")
                try:
                    page.wait_for_load_state("networkidle", timeout=5_000)
                except Exception:
                    pass  # pages that poll are never idle for long: what loaded by now is what is shown
                page.screenshot(path=str(out / f"{name}-{size}.png"), full_page=True)
                if size == "phone":
                    wide = page.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
                    if wide[0] > wide[1]:
                        note(f"scrolls sideways: {wide[0]} px wide at {wide[1]}")
            context.close()
    # every page's picture was written by this run, at both sizes
    names = {n for v in pages(demo.id).values() for n, _ in v}
    for n in names:
        for size in SIZES:
            assert (out / f"{n}-{size}.png").stat().st_mtime >= started - 1, f"no screenshot of {n} at {size}"
    assert not problems, "\n".join(problems)
