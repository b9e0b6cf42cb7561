#!/usr/bin/env bash
# Static checks, as CI runs them: ruff lint, ruff format (no changes allowed) and mypy.
# Settings in pyproject.toml. Exits non-zero on the first finding.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bin="$root/.venv/bin"
echo "[check] ruff check"
"$bin/ruff" check .
echo "[check] ruff format --check"
"$bin/ruff" format --check .
echo "[check] mypy"
"$bin/mypy"
