# Sourced: the CPython versions the ROS 2 Jazzy wheels exist for, in the order bootstrap.sh
# prefers them (3.12 first: Ubuntu 24.04's, Jazzy's platform), and where to find each.
SUPPORTED_PYTHONS=(3.12 3.11 3.13 3.10)

# The path of a CPython <version> interpreter on PATH or under pyenv, or nonzero status.
python_for() {
  local version="$1" candidate
  for candidate in "python$version" "$HOME/.pyenv/versions/$version"*/bin/"python$version"; do
    if command -v "$candidate" >/dev/null 2>&1 &&
       "$candidate" -c "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$version'.split('.'))))" \
         2>/dev/null; then
      command -v "$candidate"; return 0
    fi
  done
  return 1
}
