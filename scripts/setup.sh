#!/usr/bin/env bash
# Create .venv with rtctl installed editable (and the test tools). Safe to rerun.
# One line per step; a step's full output is shown only if it fails (then the script exits 1).
#   bash scripts/setup.sh          rtctl with the test and lint tools ([dev]); what scripts/test.sh runs
#   bash scripts/setup.sh --run    rtctl alone, without the test tools (scripts/demo.sh: a quicker start)
set -euo pipefail
cd "$(dirname "$0")/.."
dev=dev
if [ "${1:-}" = "--run" ]; then
  dev=""
fi
log=$(mktemp)
trap 'rm -f "$log"' EXIT

step() {
  local what=$1
  shift
  printf 'setup: %s ... ' "$what"
  local t0=$SECONDS
  if "$@" >"$log" 2>&1; then
    echo "ok ($((SECONDS - t0)) s)"
  else
    echo "FAILED"
    cat "$log" >&2
    echo "setup: '$what' failed; the output above is pip's (or venv's)" >&2
    exit 1
  fi
}

if [ ! -x .venv/bin/python ]; then
  step "create .venv" python3 -m venv .venv
fi
step "pip, setuptools, wheel up to date" .venv/bin/python -m pip install -q --upgrade pip setuptools wheel
# The [fast] extra builds scikit-sparse (CHOLMOD, the planner's fast FE solves) against the system
# SuiteSparse: as root it is installed here; otherwise the planner falls back to SuperLU.
extras="${dev:+$dev,}fast"
if [ ! -e /usr/include/suitesparse/cholmod.h ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    step "SuiteSparse and OpenBLAS for the planner (apt)" \
      sh -c 'apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q libsuitesparse-dev libopenblas0-pthread'
  else
    echo "setup: no SuiteSparse headers (apt-get install libsuitesparse-dev): the planner uses SuperLU"
    extras="$dev"
    step "uvloop" .venv/bin/python -m pip install -q 'uvloop>=0.19'
  fi
fi
step "rtctl editable${extras:+ with [$extras]}" .venv/bin/python -m pip install -q -e ".${extras:+[$extras]}"
