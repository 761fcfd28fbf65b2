#!/usr/bin/env bash
# Create .venv with a CPython the ROS 2 Jazzy wheels exist for (3.12 first, then 3.11, 3.13,
# 3.10; SAMPLE_CONSENSUS_PYTHON=3.11 asks for one), install that version's lock
# (requirements/py<version>.txt, every package pinned) and this package, both with the pinned
# installer of requirements/installer.txt (uv; pip would take four times as long). Idempotent:
# a second run only reinstalls the package itself. Nothing is compiled to bytecode at install
# time: Python compiles what it imports anyway.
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
  echo "bootstrap: $venv with CPython $version ($python); installing its lock" >&2
fi
lock="$repo/requirements/py$version.txt"
if [ ! -f "$lock" ]; then
  echo "bootstrap: no lock for CPython $version ($lock); the supported ones: ${SUPPORTED_PYTHONS[*]}" >&2
  exit 1
fi
installer="$repo/requirements/installer.txt"
stamp="$venv/.requirements.sha256"
wanted="$(cat "$installer" "$lock" | sha256sum | cut -d' ' -f1)"
# the system's certificates: a registry behind a proxy of its own CA is then reached as pip does
uv_pip=("$venv/bin/uv" pip --quiet --system-certs)
if [ "$(cat "$stamp" 2>/dev/null)" != "$wanted" ]; then
  quiet_pip install --quiet --no-compile --no-deps -r "$installer"
  "${uv_pip[@]}" install --python "$venv/bin/python" -r "$lock"
  echo "$wanted" > "$stamp"
fi
# Built as a wheel by the lock's setuptools (PEP 517, not setup.py install, which would follow
# setup.cfg's script folder and leave bin/ empty), not by one fetched for the build.
"${uv_pip[@]}" install --python "$venv/bin/python" --no-deps --reinstall --no-build-isolation "$repo"
