"""A schema-driven fuzz of the whole API (schemathesis over /api/openapi.json): zero 500s, every
error in the one ``{"detail": ...}`` shape.

Loopback only. Starts its own API (uvicorn) on a free port with the embedded settings (SQLite, the
SQL broker) in a fresh data directory, or against PostgreSQL + Redis with ``--database-url`` and
``--broker-url``; creates an admin and a demonstrator, and sends every operation
``--examples`` generated requests as each of them (and without credentials).

    .venv/bin/python -m bench.fuzz --examples 30
    .venv/bin/python -m bench.fuzz --examples 30 --database-url postgresql+psycopg://postgres@127.0.0.1/demoat_fuzz \\
        --broker-url redis://127.0.0.1:6379/14

Needs ``pip install schemathesis`` (not a runtime dependency).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import dataclass, field

from bench._server import api_server, bench_env, configuration, run_child

# Operations whose side effects would end the run's own credentials, or send requests off this
# machine (registering a robot makes the API call the URL it is given)
SELF_HARM = {("POST", "/api/auth/logout"), ("POST", "/api/robots")}


@dataclass
class FuzzReport:
    requests: int = 0
    by_status: Counter = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)  # 5xx or a body outside the error shape
    operations: int = 0
    seconds: float = 0.0

    def ok(self) -> bool:
        return not self.failures


def _check(case, response) -> str | None:
    status = response.status_code
    where = f"{case.method} {case.formatted_path}"
    if status >= 500 and not (status == 503 and case.formatted_path == "/api/health"):  # health's documented 503
        return f"{status} on {where}: {response.text[:200]!r} (query={case.query!r})"
    if status >= 400 and case.method != "HEAD" and case.formatted_path != "/api/health":
        try:
            body = response.json()
        except ValueError:
            return f"{status} on {where} is not JSON: {response.text[:120]!r}"
        if not isinstance(body, dict) or set(body) != {"detail"}:
            return f"{status} on {where} is not {{'detail': ...}}: {str(body)[:120]}"
    return None


def fuzz(
    base_url: str,
    identities: dict[str, dict[str, str]],
    examples: int = 20,
    seed: int = 0,
    protect_user_ids: tuple[int, ...] = (),
    deadline_s: float = 600.0,
) -> FuzzReport:
    """Send each operation of the app's OpenAPI schema ``examples`` generated requests per identity."""
    import schemathesis

    schema = schemathesis.openapi.from_url(f"{base_url}/api/openapi.json")
    report = FuzzReport()
    started = time.monotonic()
    ops = [r.ok() for r in schema.get_all_operations()]
    report.operations = len(ops)
    for op in ops:
        if (op.method.upper(), op.path) in SELF_HARM:
            continue
        for who, headers in identities.items():
            if time.monotonic() - started > deadline_s:
                report.failures.append(f"stopped at the {deadline_s:.0f} s bound before {op.method} {op.path}")
                report.seconds = time.monotonic() - started
                return report
            _fuzz_operation(op, who, headers, base_url, examples, protect_user_ids, report)
    report.seconds = time.monotonic() - started
    return report


def _fuzz_operation(
    op,
    who: str,
    headers: dict[str, str],
    base_url: str,
    examples: int,
    protect_user_ids: tuple[int, ...],
    report: FuzzReport,
) -> None:
    from hypothesis import HealthCheck, Phase, given, settings

    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
        phases=[Phase.explicit, Phase.generate],
    )
    @given(case=op.as_strategy())
    def run(case) -> None:
        for k in [k for k in case.path_parameters or {} if k == "user_id"]:
            if case.path_parameters[k] in protect_user_ids:  # do not reset our own passwords
                case.path_parameters[k] = 10**6
        try:
            response = case.call(base_url=base_url, headers=dict(headers), timeout=30)
        except Exception as e:  # noqa: BLE001 - a dropped connection is a failure too
            report.failures.append(f"{case.method} {case.formatted_path} as {who}: {type(e).__name__}: {e}")
            return
        report.requests += 1
        report.by_status[response.status_code] += 1
        problem = _check(case, response)
        if problem:
            report.failures.append(f"{problem} as {who}")

    run()


def _prepare(env: dict[str, str]) -> dict[str, dict[str, str]]:
    """Create the fuzz's people; returns their headers."""
    code = (
        "from server.db import session_scope\n"
        "from server.auth import create_user, issue_token\n"
        "from server.models import Role, TokenKind\n"
        "with session_scope() as s:\n"
        "    out = []\n"
        "    for role in (Role.admin, Role.demonstrator):\n"
        "        u = create_user(s, f'fuzz-{role.value}', role, 'fuzz-password-123')\n"
        "        out.append(issue_token(s, u, TokenKind.api)[1])\n"
        "    print(' '.join(out))\n"
    )
    admin, demo = run_child(env, code, timeout_s=120).split()[-2:]
    return {
        "admin": {"Authorization": f"Bearer {admin}"},
        "demonstrator": {"Authorization": f"Bearer {demo}"},
        "anonymous": {},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--examples", type=int, default=20, help="generated requests per operation and identity")
    p.add_argument("--database-url", default=None, help="default: SQLite in a fresh data directory")
    p.add_argument("--broker-url", default=None, help="default: the embedded SQL broker")
    p.add_argument("--deadline", type=float, default=900.0, help="stop after this many seconds")
    args = p.parse_args(argv)

    data, env = bench_env(
        "demoat-fuzz-",
        args.database_url,
        args.broker_url,
        DEMOAT_SECRET_KEY="fuzz",
        DEMOAT_LOGIN_MAX_FAILURES_PER_ADDRESS="1000000",
    )
    identities = _prepare(env)
    with api_server(env, data) as base:
        report = fuzz(base, identities, examples=args.examples, deadline_s=args.deadline, protect_user_ids=(1, 2, 3))
    config = configuration(args.database_url, args.broker_url)
    print("| configuration | operations | requests | 2xx | 4xx | 5xx | outside the error shape | seconds |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    s = report.by_status
    n5 = sum(v for k, v in s.items() if k >= 500)
    shape = sum(1 for f in report.failures if "is not" in f)
    print(
        f"| {config} | {report.operations} | {report.requests} | {sum(v for k, v in s.items() if k < 300)} | "
        f"{sum(v for k, v in s.items() if 400 <= k < 500)} | {n5} | {shape} | {report.seconds:.0f} |"
    )
    for f in report.failures[:50]:
        print("FAIL", f)
    return 0 if report.ok() else 1


if __name__ == "__main__":
    sys.exit(main())
