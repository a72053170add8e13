#!/usr/bin/env bash
# Set up everything and run the whole test suite. Extra arguments go to pytest.
# Before pytest: the linters (ruff check, ruff format --check) and the pages' type check.
set -uo pipefail
cd "$(dirname "$0")/.."
scripts/services.sh || exit 1
scripts/setup.sh || exit 1
.venv/bin/ruff check . || { echo "test.sh: ruff check failed (.venv/bin/ruff check --fix . fixes most)" >&2; exit 1; }
.venv/bin/ruff format --check . || { echo "test.sh: run .venv/bin/ruff format ." >&2; exit 1; }
(cd web && npm run --silent typecheck) || { echo "test.sh: the pages' TypeScript does not type-check" >&2; exit 1; }
.venv/bin/python -m pytest "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "test.sh: pytest collected no tests; that is a failure" >&2
  exit 1
fi
exit "$rc"
