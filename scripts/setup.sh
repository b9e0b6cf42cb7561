#!/usr/bin/env bash
# Idempotent setup: a project venv with the pinned dependencies (ROS 2 Kilted wheels included),
# the maisac_msgs interface package built into it, and maisac_ros installed editable.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
stamp_dir="$venv/.maisac-stamps"
mkdir -p "$(dirname "$venv")"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
mkdir -p "$stamp_dir"
lock_hash="$(sha256sum "$root/requirements.lock" | cut -c1-16)"
if [ ! -f "$stamp_dir/lock-$lock_hash" ]; then
  echo "[setup] installing pinned dependencies (requirements.lock)"
  "$venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip setuptools wheel
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$root/requirements.lock"
  rm -f "$stamp_dir"/lock-*; touch "$stamp_dir/lock-$lock_hash"
fi
if [ -x "$root/scripts/build_msgs.sh" ] && [ -f "$root/msg_defs/CMakeLists.txt" ]; then
  "$root/scripts/build_msgs.sh"
fi
if ! "$venv/bin/python" -c 'import maisac_ros' 2>/dev/null || [ ! -x "$venv/bin/maisac" ]; then
  echo "[setup] installing maisac_ros (editable)"
  "$venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e "$root"
fi
bash "$root/scripts/setup_browser.sh"
echo "[setup] ready: $venv"
