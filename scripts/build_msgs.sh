#!/usr/bin/env bash
# Build the maisac_msgs interface package (msg_defs/) with plain cmake and install it into the
# project venv, so that `.venv/bin/python -c "from maisac_msgs.msg import Pulse"` works with no
# environment variables. Idempotent: skipped when the stamp holds the sha256 of msg_defs/.
#
# Usage: scripts/build_msgs.sh [--force]
# Env:   VENV (default <repo>/.venv), JOBS (default 2)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${VENV:-$root/.venv}"
src="$root/msg_defs"
build="$venv/.maisac-build/msgs"          # outside git: lives inside the (ignored) venv
stamp="$venv/.maisac-stamps/msgs.sha256"
py="$venv/bin/python"

if [ ! -x "$py" ]; then
  echo "[build_msgs] no venv python at $py (run scripts/setup.sh first)" >&2
  exit 1
fi

# Hash of every file under msg_defs (path + content), independent of find's order.
src_hash="$(cd "$src" && find . -type f -print0 | LC_ALL=C sort -z | xargs -0 sha256sum \
  | sha256sum | cut -d' ' -f1)"

if [ "${1:-}" != "--force" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$src_hash" ] \
   && "$py" -c 'import maisac_msgs.msg' 2>/dev/null; then
  echo "[build_msgs] maisac_msgs up to date"
  exit 0
fi

echo "[build_msgs] building maisac_msgs into $venv"
start=$SECONDS
rm -rf "$build"
mkdir -p "$build" "$(dirname "$stamp")"
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
# The venv's python must generate and host the bindings, not the system one.
export PATH="$venv/bin:$PATH"
log="$build/build.log"
if ! {
  cmake "$src" -B "$build" \
    -DCMAKE_INSTALL_PREFIX="$venv" \
    -DCMAKE_BUILD_TYPE=Release \
    -DBUILD_TESTING=OFF \
    -DPython3_EXECUTABLE="$py" \
    -DPython3_FIND_VIRTUALENV=ONLY &&
  make -C "$build" -j"${JOBS:-2}" &&
  make -C "$build" install
} >"$log" 2>&1; then
  tail -n 40 "$log" >&2
  echo "[build_msgs] FAILED (full log: $log)" >&2
  exit 1
fi

# Check from a clean environment: the install must work without any ROS variables.
if ! env -i HOME="$HOME" PATH=/usr/bin:/bin "$py" -c 'from maisac_msgs.msg import Pulse' ; then
  echo "[build_msgs] built, but maisac_msgs does not import from $py" >&2
  exit 1
fi
echo "$src_hash" >"$stamp"
echo "[build_msgs] done in $((SECONDS - start)) s"
