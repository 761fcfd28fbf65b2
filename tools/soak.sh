#!/usr/bin/env bash
# The deep checks, for anyone changing the protocol, the launcher or the nodes, on a clean clone
# of the current commit: the whole suite but its linters under the hypothesis deep profile, the
# tests that run ROS nodes (pytest -m processes) N times in a row, then benchmarks/fault_soak.py.
# One line per part; the first failure stops the soak and keeps its logs; nothing is left
# running or in /dev/shm.
#
#   bash tools/soak.sh [--passes N] [--hours H]
#
# --passes N: passes of the process tests (default 20). --hours H: instead, passes until H hours
# have gone since the soak began (at least one). The tests run through tools/test.sh, in its
# parallel workers (SAMPLE_CONSENSUS_TEST_WORKERS): the load is part of the soak.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
passes=20
hours=""
while [ $# -gt 0 ]; do
  case "$1" in
    --passes) passes="$2"; shift 2 ;;
    --hours) hours="$2"; shift 2 ;;
    *) echo "soak: unknown argument $1 (usage: soak.sh [--passes N] [--hours H])" >&2; exit 2 ;;
  esac
done
[[ "$passes" =~ ^[1-9][0-9]*$ ]] || { echo "soak: --passes must be a whole number >= 1" >&2; exit 2; }
if [ -n "$hours" ] && ! [[ "$hours" =~ ^[0-9]+([.][0-9]+)?$ ]]; then
  echo "soak: --hours must be a number of hours" >&2; exit 2
fi

commit="$(git -C "$repo" rev-parse HEAD)"
work="$(mktemp -d "${TMPDIR:-/tmp}/sample_consensus_soak.XXXXXX")"
logs="$work/logs"
mkdir -p "$logs"
kept=""

leave_nothing() {
  # every process of the soak's clone, then the Fast DDS segments nobody maps any more
  local pids
  pids="$(pgrep -f "$work/clone" || true)"
  if [ -n "$pids" ]; then
    echo "soak: $(echo "$pids" | wc -w) processes of the soak were still running; killed" >&2
    kill -9 $pids 2>/dev/null || true
  fi
  if [ -x "$work/clone/.venv/bin/python" ]; then
    "$work/clone/.venv/bin/python" -c \
      "from sample_consensus.launch import remove_stale_shared_memory as r; r()" || true
  fi
  if [ -z "$kept" ]; then rm -rf "$work"; fi
}
trap leave_nothing EXIT

fail() {   # part, log: say which test failed, keep the logs
  local failed
  failed="$(grep -E '^(FAILED|ERROR) ' "$2" | head -3 | tr '\n' ' ' || true)"
  echo "soak: $1: failed ${failed:-(see the log)}; logs kept in $logs"
  kept=yes
  exit 1
}

began=$SECONDS
echo "soak: commit ${commit:0:12}, a clean clone in $work/clone"
git -C "$repo" diff --quiet HEAD || echo "soak: uncommitted changes in $repo are not soaked"
git clone --quiet --no-hardlinks "$repo" "$work/clone"
git -C "$work/clone" checkout --quiet "$commit"
cd "$work/clone"
unset ROS_DOMAIN_ID SAMPLE_CONSENSUS_VENV
bash tools/bootstrap.sh > "$logs/bootstrap.log" 2>&1 || fail "set-up" "$logs/bootstrap.log"
source tools/env.sh

start=$SECONDS
bash tools/test.sh -p no:cacheprovider --hypothesis-profile=deep -m "not linter" \
  > "$logs/deep.log" 2>&1 || fail "deep profile" "$logs/deep.log"
echo "soak: deep profile: passed, $(grep -Eo '[0-9]+ passed' "$logs/deep.log" | tail -1), $((SECONDS - start)) s"

start=$SECONDS
pass=0
while :; do
  pass=$((pass + 1))
  bash tools/test.sh -p no:cacheprovider -x -m processes > "$logs/processes-$pass.log" 2>&1 \
    || fail "process tests, pass $pass" "$logs/processes-$pass.log"
  if [ -n "$hours" ]; then
    awk -v gone=$((SECONDS - began)) -v h="$hours" 'BEGIN { exit !(gone < h * 3600) }' || break
  elif [ "$pass" -ge "$passes" ]; then
    break
  fi
done
echo "soak: process tests: $pass passes in a row passed, $(grep -Eo '[0-9]+ passed' "$logs/processes-1.log" | tail -1) each, $((SECONDS - start)) s"

start=$SECONDS
python benchmarks/fault_soak.py > "$logs/fault_soak.log" 2>&1 \
  || fail "fault soak" "$logs/fault_soak.log"
echo "soak: fault soak: passed ($(grep -E '^(false drops|finished)' "$logs/fault_soak.log" | tr '\n' ';' | sed 's/;$//')), $((SECONDS - start)) s"
echo "soak: all passed in $((SECONDS - began)) s"
