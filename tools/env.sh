# Source after tools/bootstrap.sh: the venv on PATH, the ament index of its prefix, and a ROS graph
# of this shell's own (a domain id unless one is set, discovery on this host only).
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${SAMPLE_CONSENSUS_VENV:-$repo/.venv}"
export PATH="$venv/bin:$PATH"
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  # Reserve the id as runs and test sessions do (launch.reserve_domain_id: a lock file per id),
  # held by this shell until it exits: a random id alone once collided with a test session's,
  # and a run in this shell disturbed that session's runs.
  sc_domain_locks="${TMPDIR:-/tmp}/sample_consensus_domains"
  mkdir -p "$sc_domain_locks"
  for sc_domain_id in $(shuf -i 1-100); do
    exec {sc_domain_fd}>"$sc_domain_locks/$sc_domain_id.lock"
    if flock -n "$sc_domain_fd"; then
      export ROS_DOMAIN_ID="$sc_domain_id"
      break
    fi
    exec {sc_domain_fd}>&-
  done
  [ -n "${ROS_DOMAIN_ID:-}" ] || echo "env.sh: every ROS domain id 1..100 is held" >&2
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
