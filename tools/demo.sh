#!/usr/bin/env bash
# Set up (first time) and run the main job on the default config; extra arguments go to the command.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/tools/bootstrap.sh"
source "$repo/tools/env.sh"
cd "$repo"
exec sample-consensus simulate config/example1.yaml --out runs/example1 "$@"
