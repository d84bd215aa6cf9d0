#!/usr/bin/env bash
# Create and maintain the project's virtual environment (.venv):
#   1. the venv itself (python3 -m venv),
#   2. pinned dependencies (requirements.txt with constraints.txt),
#   3. the wheel CMake include-path fix (see docs/ros2-on-pip.md),
#   4. the gvpwm_msgs interface package (msg_defs/), built with plain cmake into the venv,
#   5. the project itself, installed editable.
# Each step is skipped when a stamp file holds the hash of what it was built from,
# so a second run with nothing changed takes well under a second.
# Stamps live inside the venv: deleting .venv redoes everything.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
STAMPS="$VENV/.gvpwm-stamps"
MSG_SRC="$ROOT/msg_defs"
MSG_BUILD="$ROOT/build/msg_defs"
PYTHON="${PYTHON:-python3}"   # interpreter that creates the venv (3.11)

log() { printf 'setup: %s\n' "$*"; }

# sha256 over the named files' contents (and names), in the order given.
hash_files() {
    local f
    for f in "$@"; do
        printf '%s\n' "${f#"$ROOT"/}"
        cat "$f"
    done | sha256sum | cut -d' ' -f1
}

# up_to_date NAME HASH: true when stamp NAME holds HASH.
up_to_date() { [[ -f "$STAMPS/$1" && "$(cat "$STAMPS/$1")" == "$2" ]]; }
stamp() { mkdir -p "$STAMPS"; printf '%s\n' "$2" > "$STAMPS/$1"; }

# pip without the local-index noise ("Location ... is ignored") of this machine's pip config.
pip_quiet() {
    "$PY" -m pip "$@" 2>&1 | { grep -v 'is ignored: it is neither a file nor a directory' || true; }
}

# --- 1. the venv --------------------------------------------------------------
if [[ ! -x "$PY" ]]; then
    log "creating $VENV with $("$PYTHON" --version)"
    "$PYTHON" -m venv "$VENV"
fi

# --- 2. dependencies ------------------------------------------------------------
DEPS_HASH="$(hash_files "$ROOT/requirements.txt" "$ROOT/constraints.txt")"
if ! up_to_date deps "$DEPS_HASH"; then
    log "installing requirements.txt (constrained by constraints.txt)"
    pip_quiet install --disable-pip-version-check -q \
        -r "$ROOT/requirements.txt" -c "$ROOT/constraints.txt"
    stamp deps "$DEPS_HASH"
fi

# --- 3. CMake include-path fix ---------------------------------------------------
# The ROS wheels' exported CMake files name the wheel builder's Python and numpy
# include dirs; point them at this venv's own, or building msg_defs/ fails.
# Checked on every run (a grep, milliseconds): a reinstalled wheel brings them back.
mapfile -t BUILDER_FILES < <(grep -l -e '/opt/python/cp311-cp311' "$VENV"/share/*/cmake/*.cmake 2>/dev/null || true)
if (( ${#BUILDER_FILES[@]} > 0 )); then
    PY_INCLUDE="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
    NP_INCLUDE="$("$PY" -c 'import numpy; print(numpy.get_include())')"
    log "pointing ${#BUILDER_FILES[@]} wheel CMake files at $PY_INCLUDE and $NP_INCLUDE"
    sed -i \
        -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$NP_INCLUDE#g" \
        -e "s#/opt/python/cp311-cp311/include/python3.11#$PY_INCLUDE#g" \
        "${BUILDER_FILES[@]}"
    if grep -l -e '/opt/python/cp311-cp311' "${BUILDER_FILES[@]}" >&2; then
        log "error: builder paths are left in the files above (a new numpy layout?)"
        exit 1
    fi
fi

# --- 4. gvpwm_msgs (msg_defs/) -----------------------------------------------------
# Rebuilt when its sources or the dependencies change.
MSG_FILES=("$MSG_SRC/CMakeLists.txt" "$MSG_SRC/package.xml")
MSG_FILES+=("$MSG_SRC"/msg/*.msg)
MSG_HASH="$(printf '%s %s\n' "$(hash_files "${MSG_FILES[@]}")" "$DEPS_HASH" | sha256sum | cut -d' ' -f1)"
if ! up_to_date msgs "$MSG_HASH"; then
    log "building msg_defs/ (gvpwm_msgs) into the venv (about 20 s)"
    rm -rf "$MSG_BUILD"    # a stale cache may name another venv
    mkdir -p "$MSG_BUILD"
    AMENT_PREFIX_PATH="$VENV" cmake -S "$MSG_SRC" -B "$MSG_BUILD" \
        -DCMAKE_PREFIX_PATH="$VENV" \
        -DCMAKE_INSTALL_PREFIX="$VENV" \
        -DPython3_EXECUTABLE="$PY" \
        -DBUILD_TESTING=OFF \
        > "$ROOT/build/msg_defs-configure.log" 2>&1 \
        || { tail -n 40 "$ROOT/build/msg_defs-configure.log"; exit 1; }
    cmake --build "$MSG_BUILD" -j "$(nproc)" > "$ROOT/build/msg_defs-build.log" 2>&1 \
        || { tail -n 40 "$ROOT/build/msg_defs-build.log"; exit 1; }
    cmake --install "$MSG_BUILD" > "$ROOT/build/msg_defs-install.log" 2>&1 \
        || { tail -n 40 "$ROOT/build/msg_defs-install.log"; exit 1; }
    "$PY" -c 'import gvpwm_msgs.msg as m; m.VideoPlan(); m.ActionCommand(); m.Task(); m.PlannerStatus(); m.EpisodeStatus()'
    stamp msgs "$MSG_HASH"
fi

# --- 5. the project, editable -----------------------------------------------------
# Dependencies are already pinned in; --no-build-isolation uses the venv's setuptools.
PROJECT_HASH="$(hash_files "$ROOT/pyproject.toml")"
if ! up_to_date project "$PROJECT_HASH"; then
    log "installing gvpwm_ros (editable)"
    pip_quiet install --disable-pip-version-check -q --no-deps --no-build-isolation -e "$ROOT"
    stamp project "$PROJECT_HASH"
fi

log "ready: $VENV"
