#!/usr/bin/env bash
# Set up (venv, Debian test services) and run the whole test suite.
#   bash scripts/test.sh            everything: unit, fuzz, doctests, HIL (the emulators as processes)
#   bash scripts/test.sh --fast     the edit loop: unit, fuzz and doctests, no HIL (README, "Tests")
#   bash scripts/test.sh ARGS...    pytest with ARGS alone (one file, -k, ...), after the set-up
# The unit, fuzz and doctest part runs on every core (pytest-xdist): none of it measures time.
# The HIL tests run one at a time after it: each is a cell of processes answering the robot in
# real time, and two at once would starve each other's 4 ms cycle on this 2-core machine.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = "--fast" ]; then
  shift
  [ -x .venv/bin/pytest ] || bash scripts/setup.sh  # a venv made by scripts/demo.sh has no test tools
  # Fewer property examples and a 5 s coverage-guided box (CI runs 150 examples and 15 s).
  export HYPOTHESIS_PROFILE="${HYPOTHESIS_PROFILE:-fast}" RTCTL_FUZZ_SECONDS="${RTCTL_FUZZ_SECONDS:-5}"
  # The unit tests marked slow (over ~2 s each: FE convergence, whole CLI plans, the report in a browser) run in the full suite.
  exec .venv/bin/python -m pytest -q -n auto -m "not slow" tests/unit tests/fuzz rtctl drivers sim "$@"
fi
need=()
command -v mosquitto >/dev/null 2>&1 || need+=(mosquitto)
command -v mosquitto_sub >/dev/null 2>&1 || need+=(mosquitto-clients)
command -v systemd-analyze >/dev/null 2>&1 || need+=(systemd)
command -v chromium >/dev/null 2>&1 || need+=(chromium)  # the demo report's browser test
if [ "${#need[@]}" -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q && apt-get install -y -q "${need[@]}"
  else
    echo "tests need: ${need[*]} (sudo apt-get install ${need[*]})" >&2
    exit 2
  fi
fi
bash scripts/setup.sh
if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest -q "$@"
fi
status=0
.venv/bin/python -m pytest -q -n auto tests/unit tests/fuzz rtctl drivers sim || status=$?
.venv/bin/python -m pytest -q tests/hil || status=$?
exit "$status"
