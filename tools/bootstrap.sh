#!/usr/bin/env bash
# Create .venv (CPython 3.11, which the pinned ROS 2 Jazzy wheels and requirements.txt are for),
# install every pinned dependency and this package, and print the environment to source.
# Idempotent: a second run only reinstalls the package itself.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${SAMPLE_CONSENSUS_VENV:-$repo/.venv}"

# pip warns once per package about find-links folders some machines configure but lack.
quiet_pip() {
  "$venv/bin/python" -m pip --disable-pip-version-check "$@" 2>&1 | { grep -v '^WARNING: Location .* is ignored' || true; }
}

find_python() {
  for candidate in python3.11 "$HOME/.pyenv/versions/3.11"*/bin/python3.11 python3; do
    if command -v "$candidate" >/dev/null 2>&1 &&
       "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
      command -v "$candidate"; return 0
    fi
  done
  echo "bootstrap: CPython 3.11 is needed (the pinned ROS 2 wheels are built for it)" >&2
  return 1
}

if [ ! -x "$venv/bin/python" ]; then
  "$(find_python)" -m venv "$venv"
fi
stamp="$venv/.requirements.sha256"
wanted="$(sha256sum "$repo/requirements.txt" | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$wanted" ]; then
  quiet_pip install --quiet -r "$repo/requirements.txt"
  echo "$wanted" > "$stamp"
fi
quiet_pip install --quiet --no-deps --force-reinstall "$repo"
