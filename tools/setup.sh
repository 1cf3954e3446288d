# Sourced by ./formation. Builds, idempotently, everything the workspace needs:
#   1. a project-local virtual environment (.venv) with the pinned wheels of requirements.lock
#      (ROS 2 Jazzy comes from PyPI `ros-jazzy-*` wheels: there is no apt ROS on these machines);
#   2. the repair of the wheels' CMake exports (tools/repair_cmake_paths.py says why);
#   3. `colcon build` of src/ into install/.
# Each step keeps a stamp (a hash of its inputs) and is skipped when its inputs did not change,
# so a second run takes a few seconds.

FORMATION_MIN_PY=311   # numpy/scipy pins need >= 3.11; the ros-jazzy wheels stop at cp313
FORMATION_MAX_PY=313

formation_log() { printf '[formation setup] %s\n' "$*" >&2; }

formation_find_python() {
  local candidates=("${FORMATION_PYTHON:-}" python3.11 python3.12 python3.13 python3)
  local py ver
  for py in "${candidates[@]}"; do
    [ -n "$py" ] || continue
    command -v "$py" >/dev/null 2>&1 || continue
    ver=$("$py" -c 'import sys; print(sys.version_info[0]*100+sys.version_info[1])' 2>/dev/null) || continue
    if [ "$ver" -ge "$FORMATION_MIN_PY" ] && [ "$ver" -le "$FORMATION_MAX_PY" ]; then
      echo "$py"; return 0
    fi
  done
  formation_log "error: no usable Python found: need CPython 3.11 to 3.13 (python3.11, python3.12,"
  formation_log "       python3.13 or python3 on PATH, or FORMATION_PYTHON=/path/to/python)."
  formation_log "       Debian/Ubuntu: sudo apt install python3 python3-venv"
  return 1
}

formation_hash_tree() {
  # Hash of the file names and contents under the given paths (build inputs).
  (cd "$ROOT" && find "$@" -type f -not -path '*/__pycache__/*' -not -name '*.pyc' -print0 \
     | sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)
}

formation_setup() {
  # One set-up at a time per checkout: two commands started together (a run and the tests, say)
  # would otherwise build into the same build/ and install/ at once. The lock ends with the subshell.
  (
    flock 9
    formation_setup_locked
  ) 9>"$ROOT/.setup.lock"
}

formation_setup_locked() {
  local venv="$ROOT/.venv" py lock_hash src_hash
  if [ ! -x "$venv/bin/python" ]; then
    py=$(formation_find_python) || return 1
    formation_log "creating virtual environment .venv with $py ($("$py" --version 2>&1))"
    if ! "$py" -m venv "$venv"; then
      formation_log "error: '$py -m venv' failed; on Debian/Ubuntu install python3-venv"
      return 1
    fi
  fi
  lock_hash=$(formation_hash_tree requirements.lock tools/repair_cmake_paths.py)
  if [ "$(cat "$venv/.lock-stamp" 2>/dev/null)" != "$lock_hash" ]; then
    formation_log "installing pinned wheels from requirements.lock (first run: about a minute)"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$ROOT/requirements.lock"
    "$venv/bin/python" "$ROOT/tools/repair_cmake_paths.py" "$venv"
    echo "$lock_hash" > "$venv/.lock-stamp"
    rm -f "$ROOT/install/.build-stamp"
  fi
  src_hash=$(formation_hash_tree src config)
  if [ "$(cat "$ROOT/install/.build-stamp" 2>/dev/null)" != "$src_hash" ]; then
    formation_log "colcon build (src/ or config/ changed)"
    mkdir -p "$ROOT/log"
    (
      cd "$ROOT"
      export VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH"
      export AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv"
      unset PYTHONPATH
      colcon --log-base "$ROOT/log" build --base-paths src --build-base "$ROOT/build" \
        --install-base "$ROOT/install" --event-handlers console_direct- \
        --cmake-args -DPython3_EXECUTABLE="$venv/bin/python" -DBUILD_TESTING=OFF \
        > "$ROOT/log/colcon-build.txt" 2>&1 \
        || { tail -40 "$ROOT/log/colcon-build.txt" >&2; formation_log "error: colcon build failed (log/colcon-build.txt)"; exit 1; }
    ) || return 1
    echo "$src_hash" > "$ROOT/install/.build-stamp"
  fi
}

formation_activate() {
  # The workspace environment, as `source .venv/bin/activate && source install/setup.bash` gives.
  export VIRTUAL_ENV="$ROOT/.venv"
  export PATH="$VIRTUAL_ENV/bin:$PATH"
  export AMENT_PREFIX_PATH="$VIRTUAL_ENV" CMAKE_PREFIX_PATH="$VIRTUAL_ENV"
  set +u
  # shellcheck disable=SC1091
  source "$ROOT/install/setup.bash"
  set -u
  export FORMATION_ROOT="$ROOT"
}
