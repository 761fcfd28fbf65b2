#!/usr/bin/env bash
# Create .venv with a CPython the ROS 2 Jazzy wheels exist for (3.12 first, then 3.11, 3.13,
# 3.10; SAMPLE_CONSENSUS_PYTHON=3.11 asks for one), install that version's lock
# (requirements/py<version>.txt, every package pinned) and this package.
# Idempotent: a second run only reinstalls the package itself. --no-compile: Python compiles
# what it imports anyway, and a quarter of the install's time went to compiling every module.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${SAMPLE_CONSENSUS_VENV:-$repo/.venv}"
source "$repo/tools/pythons.sh"

# pip warns once per package about find-links folders some machines configure but lack.
quiet_pip() {
  "$venv/bin/python" -m pip --disable-pip-version-check "$@" 2>&1 | { grep -v '^WARNING: Location .* is ignored' || true; }
}

find_python() {
  local version
  for version in ${SAMPLE_CONSENSUS_PYTHON:-${SUPPORTED_PYTHONS[@]}}; do
    if python_for "$version"; then return 0; fi
  done
  echo "bootstrap: no CPython ${SAMPLE_CONSENSUS_PYTHON:-${SUPPORTED_PYTHONS[*]}} found (the ROS 2 Jazzy wheels exist for 3.10 to 3.13)" >&2
  return 1
}

if [ -x "$venv/bin/python" ]; then
  version="$("$venv/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
  if [ -n "${SAMPLE_CONSENSUS_PYTHON:-}" ] && [ "$version" != "$SAMPLE_CONSENSUS_PYTHON" ]; then
    echo "bootstrap: $venv is CPython $version, not $SAMPLE_CONSENSUS_PYTHON; remove it or set SAMPLE_CONSENSUS_VENV" >&2
    exit 1
  fi
else
  python="$(find_python)"
  "$python" -m venv "$venv"
  version="$("$venv/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
  # said once: which interpreter was found depends on PATH and on HOME (pyenv)
  echo "bootstrap: $venv with CPython $version ($python); installing its lock, a few minutes" >&2
fi
lock="$repo/requirements/py$version.txt"
if [ ! -f "$lock" ]; then
  echo "bootstrap: no lock for CPython $version ($lock); the supported ones: ${SUPPORTED_PYTHONS[*]}" >&2
  exit 1
fi
stamp="$venv/.requirements.sha256"
wanted="$(sha256sum "$lock" | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$wanted" ]; then
  quiet_pip install --quiet --no-compile -r "$lock"
  echo "$wanted" > "$stamp"
fi
# Built as a wheel whatever pip the interpreter brought: Debian's python3.11 (pip 23.0) would run
# setup.py install instead, which follows setup.cfg's script folder and leaves bin/ empty. Built
# by the lock's setuptools, not one fetched for the build.
quiet_pip install --quiet --no-deps --force-reinstall --use-pep517 --no-build-isolation "$repo"
