#!/usr/bin/env bash
# Set up what the project needs (system packages, the pinned venvs) if needed, then run a job:
#   scripts/dev.sh demo [patrol_sim args]   a simulated patrol with its report in report/
#   scripts/dev.sh test                     everything CI runs (.ci/run), in this order
#                                           (each suite: the pure-algorithm modules on every
#                                           core first, then the node modules one at a time):
#       1. the whole suite in the project venv (.venv, Python 3.11, requirements.txt);
#       2. the whole suite again, colcon build included, in .venv-ubuntu24.04: Python 3.11
#          with the robot laptop's versions (Ubuntu 24.04's Jazzy: scripts/ubuntu-24.04.txt);
#       3. the pure-algorithm tests (no rclpy) on Python 3.12 from pyenv (.venv-py312).
#   scripts/dev.sh test [pytest args]       pytest with these args in the project venv only
#   scripts/dev.sh venvs                    set up the venvs of steps 2 and 3 only
#   scripts/dev.sh bench                    the benchmarks (figures, not pass/fail)
#   scripts/dev.sh eval [chaos_patrol_eval args]
#   scripts/dev.sh python ...               anything else inside the venv
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
python=${PYTHON:-python3}

# ---------------------------------------------------------------- system packages (apt)
# The one list of system packages: scripts/apt-packages.txt (Debian/Ubuntu names, one per
# line, # comments). The missing ones are installed with apt-get (as root, or with a sudo that
# needs no password). Where that is not possible the run goes on and says what to install:
# the firmware tests then skip and say why. Under CI=true a missing package fails the run.
system_packages() {
  local list="$root/scripts/apt-packages.txt" missing=() pkg sudo=""
  [ -f "$list" ] || return 0
  if ! command -v dpkg-query >/dev/null; then
    echo "[dev] no dpkg here: install the packages of scripts/apt-packages.txt yourself" >&2
    return 0
  fi
  while read -r pkg; do
    pkg=${pkg%%#*}; pkg=$(echo "$pkg" | xargs)
    [ -n "$pkg" ] || continue
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "ok installed" || missing+=("$pkg")
  done < "$list"
  [ ${#missing[@]} -eq 0 ] && return 0
  [ "$(id -u)" -eq 0 ] || { command -v sudo >/dev/null && sudo -n true 2>/dev/null && sudo="sudo -n"; }
  if [ "$(id -u)" -eq 0 ] || [ -n "$sudo" ]; then
    echo "[dev] installing system packages: ${missing[*]}" >&2
    local log
    log=$(mktemp)
    if { $sudo apt-get update -q && DEBIAN_FRONTEND=noninteractive \
           $sudo apt-get install -y -q "${missing[@]}"; } > "$log" 2>&1; then
      rm -f "$log"; return 0
    fi
    tail -20 "$log" >&2; rm -f "$log"
    echo "[dev] apt-get failed" >&2
  fi
  echo "[dev] missing system packages: sudo apt-get install ${missing[*]}" \
       "(the firmware tests skip without them)" >&2
  case "${CI:-}" in true|1|yes) echo "[dev] CI=true: the system packages are required" >&2; exit 1 ;; esac
}

# ---------------------------------------------------------------- venvs
# make_venv DIR PYTHON REQUIREMENTS CONSTRAINTS [own]: create or update DIR to the pins.
# A venv named by CHAOS_PATROL_VENV ("own") is the user's: it is updated, never deleted.
make_venv() {
  local dir=$1 py=$2 req=$3 con=$4 own=${5:-}
  local stamp="$dir/.chaos_patrol-requirements" want
  want=$(cat "$req" "$con" | sha256sum | cut -d' ' -f1)
  if [ -x "$dir/bin/python" ] && [ "$(cat "$stamp" 2>/dev/null)" = "$want" ]; then
    return 0
  fi
  if [ -x "$dir/bin/python" ] && [ -n "$own" ]; then
    echo "[dev] updating $dir to the pinned packages" >&2
  else
    echo "[dev] creating $dir (pinned packages; about a minute)" >&2
    rm -rf "$dir"
    "$py" -m venv "$dir"
  fi
  local log="$dir/.install.log"
  if ! "$dir/bin/python" -m pip install -q --disable-pip-version-check \
      -r "$req" -c "$con" > "$log" 2>&1; then
    grep -v "^WARNING: Location" "$log" | tail -40 >&2
    echo "[dev] pip install into $dir failed; full log in $log" >&2
    exit 1
  fi
  echo "$want" > "$stamp"
}

# pinned: FILE...: the requirement lines of FILEs with the versions of
# scripts/ubuntu-24.04.txt (and, for Python 3.12, its py312 overrides) put in
pinned() {
  local py312=$1; shift
  "$python" - "$root/scripts/ubuntu-24.04.txt" "$py312" "$@" <<'EOF'
import re, sys
pins, py312, files = sys.argv[1], sys.argv[2] == 'py312', sys.argv[3:]
over = {}
for line in open(pins):
    line = line.split('#')[0].strip()
    if not line:
        continue
    scope, _, req = line.rpartition(' ')
    if scope in ('', 'py312' if py312 else 'py311'):
        name = re.split('[=<>]', req)[0].strip().lower()
        if scope or name not in over:
            over[name] = req
for f in files:
    for line in open(f):
        req = line.split('#')[0].strip()
        name = re.split(r'[=<>\[ ]', req)[0].lower() if req else ''
        if py312 and (name.startswith('ros-') or name.startswith('colcon')):
            continue        # no rclpy wheels for 3.12: the pure tests only
        print(over.get(name, line.rstrip('\n')))
EOF
}

venv=${CHAOS_PATROL_VENV:-$root/.venv}
system_packages
make_venv "$venv" "$python" requirements.txt constraints.txt "${CHAOS_PATROL_VENV:-}"

export PATH="$venv/bin:$PATH"
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export MPLBACKEND=Agg
# small arrays everywhere: BLAS threads only add overhead and fight over the 2 cores
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}

run_suite() {  # run_suite NAME VENV [pure] ARGS...: pytest in VENV, timed
  # The pure-algorithm modules (test/purity.py) run on every core (pytest-xdist); the
  # modules that start nodes and time real links run after them, one at a time.
  local name=$1 dir=$2 only=""; shift 2
  [ "${1:-}" = pure ] && { only=pure; shift; }
  local t0=$SECONDS jobs
  jobs=$(nproc 2>/dev/null || echo 2); [ "$jobs" -gt 4 ] && jobs=4
  echo "[dev] == $name ($("$dir/bin/python" -c 'import sys; print(sys.version.split()[0])'))" >&2
  PATH="$dir/bin:$PATH" CHAOS_PATROL_SELECT=pure "$dir/bin/python" -m pytest -n "$jobs" "$@"
  if [ -z "$only" ]; then
    PATH="$dir/bin:$PATH" CHAOS_PATROL_SELECT=ros "$dir/bin/python" -m pytest "$@"
  fi
  echo "[dev] == $name passed in $((SECONDS - t0)) s" >&2
}

ci_venvs() {  # the venvs of steps 2 and 3
  local tmp py312
  tmp=$(mktemp -d)
  pinned py311 requirements.txt > "$tmp/req-2404.txt"
  pinned py311 constraints.txt > "$tmp/con-2404.txt"
  make_venv "$root/.venv-ubuntu24.04" "$python" "$tmp/req-2404.txt" "$tmp/con-2404.txt"
  # pyenv's own 3.12 (its shim fails unless 3.12 is selected), else one on PATH
  py312=${PYTHON312:-$(ls -d "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.12*/bin/python3.12 \
    2>/dev/null | tail -1)}
  if [ -z "$py312" ] && python3.12 --version > /dev/null 2>&1; then
    py312=$(command -v python3.12)
  fi
  if [ -z "$py312" ] || [ ! -x "$py312" ]; then
    echo "[dev] Python 3.12 not found (pyenv install 3.12, or set PYTHON312)" >&2
    exit 1
  fi
  pinned py312 requirements.txt > "$tmp/req-312.txt"
  pinned py312 constraints.txt > "$tmp/con-312.txt"
  make_venv "$root/.venv-py312" "$py312" "$tmp/req-312.txt" "$tmp/con-312.txt"
  rm -rf "$tmp"
}

ci_tests() {
  local t0=$SECONDS
  run_suite "1/3 main suite" "$venv" -q
  ci_venvs
  run_suite "2/3 the whole suite on Ubuntu 24.04's versions" "$root/.venv-ubuntu24.04" -q
  run_suite "3/3 pure-algorithm tests on Python 3.12" "$root/.venv-py312" pure \
    -q -p no:cacheprovider
  echo "[dev] all three passed in $((SECONDS - t0)) s" >&2
}

job=${1:-test}
shift || true
case "$job" in
  demo)  exec "$venv/bin/python" -m chaos_patrol.patrol_sim "$@" ;;
  test)  if [ $# -eq 0 ]; then ci_tests; else PATH="$venv/bin:$PATH" exec "$venv/bin/python" -m pytest "$@"; fi ;;
  venvs) ci_venvs ;;
  bench) for b in benchmarks/*.py; do echo "== $b"; "$venv/bin/python" "$b"; done ;;
  eval)  exec "$venv/bin/python" -m chaos_patrol.evaluation.cli "$@" ;;
  python) exec "$venv/bin/python" "$@" ;;
  *) echo "usage: scripts/dev.sh {demo|test|venvs|bench|eval|python} [args]" >&2; exit 2 ;;
esac
