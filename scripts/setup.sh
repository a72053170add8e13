#!/usr/bin/env bash
# Create .venv and install DemoAT with its test tools. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
# torch first, pinned: 2.13.0 is the CPU build on this machine's disk; an unpinned torch would pull
# a multi-GB CUDA build. On a GPU machine, install a CUDA build of torch before running this.
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
  .venv/bin/python -m pip install --quiet "torch==${DEMOAT_TORCH_VERSION:-2.13.0}"
fi
.venv/bin/python -m pip install --quiet -e ".[test]"
# The web pages: TypeScript bundled with esbuild into web/static/dist (served locally, no CDN).
if ! command -v npm >/dev/null 2>&1; then
  echo "setup: npm (Node.js 18 or newer) is needed to build the web pages" >&2
  exit 1
fi
# swagger-ui-dist depends on @scarf/scarf, whose install script reports usage: not from here
export SCARF_ANALYTICS=false
(cd web && npm ci --no-audit --no-fund --loglevel=error && npm run --silent build >/dev/null)
echo "DemoAT installed in .venv, web pages built in web/static/dist"
