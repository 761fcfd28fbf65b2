#!/usr/bin/env bash
# Resolve requirements/requirements.in into requirements/py<version>.txt for each CPython given
# (default: every one of 3.10 to 3.13 found): pip's own resolution report, in a throw-away venv
# (not `pip freeze`, which also lists the message packages the ROS wheels embed, under names
# no index serves).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$repo/tools/pythons.sh"
versions=("$@")
[ ${#versions[@]} -gt 0 ] || versions=("${SUPPORTED_PYTHONS[@]}")
for version in "${versions[@]}"; do
  python="$(python_for "$version")" || { echo "lock: no CPython $version here; skipped" >&2; continue; }
  scratch="$(mktemp -d)"
  "$python" -m venv "$scratch/venv"
  "$scratch/venv/bin/python" -m pip --disable-pip-version-check install --quiet --dry-run \
    --ignore-installed --report "$scratch/report.json" -r "$repo/requirements/requirements.in"
  "$scratch/venv/bin/python" - "$scratch/report.json" "$version" > "$repo/requirements/py$version.txt" <<'PY'
import json
import sys

report = json.load(open(sys.argv[1]))
pins = sorted((item["metadata"]["name"], item["metadata"]["version"]) for item in report["install"])
print(f"# CPython {sys.argv[2]} on x86_64, resolved from requirements.in by tools/lock.sh")
for name, version in sorted(pins, key=lambda pin: pin[0].lower()):
    print(f"{name}=={version}")
PY
  rm -rf "$scratch"
  echo "lock: requirements/py$version.txt"
done
