"""The start page after logging in: links to the pages of one's role, and the service's health in
words (not the raw JSON)."""

from tests.helpers import ARTIFACTS, PHONE


def test_the_start_page_shows_each_role_its_pages_and_health_in_words(browser, live_server, people):
    seen = {}
    for role in ("demonstrator", "annotator", "admin"):
        person = people[role]
        context = browser.new_context(**PHONE)
        page = context.new_page()
        errors = []
        page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
        page.goto(f"{live_server}/")
        page.fill("input[name=username]", person.username)
        page.fill("input[name=password]", person.password)
        page.click("button[type=submit]")
        page.wait_for_selector("#home:not([hidden]) #pages a")
        page.wait_for_selector("#health:not(:text('…'))")
        seen[role] = [a.get_attribute("href") for a in page.locator("#pages a").all()]
        health = page.inner_text("#health")
        # in words, whichever it is (a worker may or may not be running at this point of the suite)
        assert health.startswith(("All is running:", "Not everything is running")) and "{" not in health, health
        if role == "admin":
            page.screenshot(path=str(ARTIFACTS / "home-phone.png"), full_page=True)
        assert not errors, errors
        context.close()
    assert seen["demonstrator"] == ["/upload.html", "/devices.html"]
    assert seen["annotator"] == ["/upload.html", "/devices.html", "/review.html", "/label.html"]
    assert seen["admin"][4:] == [
        "/datasets.html",
        "/policies.html",
        "/robots.html",
        "/results.html",
        "/jobs.html",
        "/users.html",
        "/files.html",
    ]
