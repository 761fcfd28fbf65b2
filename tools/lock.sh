#!/usr/bin/env bash
# Resolve requirements/requirements.in into requirements/py<version>.txt for each CPython given
# (default: every 3.10 to 3.13 found), each in a new throw-away virtual environment.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$repo/tools/pythons.sh"
versions=("$@")
[ ${#versions[@]} -gt 0 ] || versions=("${SUPPORTED_PYTHONS[@]}")
for version in "${versions[@]}"; do
  python="$(python_for "$version")" || { echo "lock: no CPython $version here; skipped" >&2; continue; }
  scratch="$(mktemp -d)"
  trap 'rm -rf "$scratch"' EXIT
  "$python" -m venv "$scratch/venv"
  "$scratch/venv/bin/python" -m pip --disable-pip-version-check install --quiet \
    -r "$repo/requirements/requirements.in"
  { echo "# CPython $version on x86_64, resolved from requirements.in by tools/lock.sh"
    "$scratch/venv/bin/python" -m pip --disable-pip-version-check freeze --all |
      grep -v -E '^(pip|wheel)=='; } > "$repo/requirements/py$version.txt"
  rm -rf "$scratch"; trap - EXIT
  echo "lock: requirements/py$version.txt"
done
