#!/usr/bin/env bash
# Set up (first time) and run the main job: the distributed demo (supervisor and six agent
# processes) on the paper's Example 1; extra arguments go to `sample-consensus run`.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/tools/bootstrap.sh"
source "$repo/tools/env.sh"
cd "$repo"
exec sample-consensus run config/example1.yaml "$@"
