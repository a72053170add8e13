"""Issue 11: a bounded schema-driven fuzz of the whole OpenAPI surface (schemathesis): no 500s,
every error in the one ``{"detail": ...}`` shape. bench/fuzz.py runs the same with more examples."""

from __future__ import annotations

import pytest

pytest.importorskip("schemathesis", reason="pip install schemathesis (the fuzz's one extra dependency)")


@pytest.mark.slow
def test_fuzz_the_whole_api_as_each_role(live_server, people):
    from bench.fuzz import fuzz
    from server.auth import login_throttle

    identities = {
        "admin": people["admin"].headers,
        "demonstrator": people["demonstrator"].headers,
        "anonymous": {},
    }
    try:
        report = fuzz(
            live_server,
            identities,
            examples=3,
            deadline_s=300,
            protect_user_ids=tuple(p.id for p in people.values()),
        )
    finally:
        login_throttle.clear()
    assert report.operations > 50 and report.requests > 300
    assert report.failures == [], "\n".join(report.failures[:20])
