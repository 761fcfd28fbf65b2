#!/usr/bin/env bash
# Set up (first time) and run the whole test suite; extra arguments go to pytest.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/tools/bootstrap.sh"
source "$repo/tools/env.sh"
cd "$repo"
exec pytest "$@"
