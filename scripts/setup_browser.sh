#!/usr/bin/env bash
# A browser for the test that looks at the rerun web viewer (tests/proc/test_view_browser.py): Debian's
# chromium, installed with apt when missing (as root, or with passwordless sudo). Never fails the
# setup: without chromium that one test is skipped and says why. Tried once per venv (a stamp).
set -uo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
stamp="$root/.venv/.maisac-stamps/browser-tried"
if command -v chromium >/dev/null 2>&1 || [ -f "$stamp" ]; then
  exit 0
fi
mkdir -p "$(dirname "$stamp")"
touch "$stamp"
if ! command -v apt-get >/dev/null 2>&1; then
  echo "[setup] no chromium and no apt-get: tests/proc/test_view_browser.py will be skipped"
  exit 0
fi
if [ "$(id -u)" = 0 ]; then as_root=(); elif sudo -n true 2>/dev/null; then as_root=(sudo -n); else
  echo "[setup] no chromium, and apt needs root: tests/proc/test_view_browser.py will be skipped (apt-get install chromium)"
  exit 0
fi
echo "[setup] installing chromium (apt) for the browser test"
if ! { "${as_root[@]}" apt-get install -y -q chromium >/dev/null 2>&1 \
    || { "${as_root[@]}" apt-get update -q >/dev/null 2>&1 && "${as_root[@]}" apt-get install -y -q chromium >/dev/null 2>&1; }; }; then
  echo "[setup] apt could not install chromium: tests/proc/test_view_browser.py will be skipped"
fi
exit 0
