#!/usr/bin/env bash
# Set up (first time) and run the whole test suite; extra arguments go to pytest.
# The tests run in parallel worker processes (pytest-xdist), one more than the cores and at most
# 8: the process tests mostly wait on their nodes. SAMPLE_CONSENSUS_TEST_WORKERS=0 runs them in
# this process, one at a time (pdb, -s).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/tools/bootstrap.sh"
source "$repo/tools/env.sh"
cd "$repo"
workers="${SAMPLE_CONSENSUS_TEST_WORKERS:-$(( $(nproc) < 8 ? $(nproc) + 1 : 8 ))}"
exec pytest -n "$workers" --dist worksteal "$@"
