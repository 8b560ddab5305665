#!/usr/bin/env bash
# Set up .venv and run the thesis's experiment on the simulated cell (rtctl demo).
# Default: the quick run on the 4 mm plate (tool moved 12x faster than programmed; the output says
# so), under 3 minutes.  --faithful runs at the thesis's programmed feed instead (see README for its
# duration).  Other arguments go to `rtctl demo` (e.g. --all, --all-plans, --json, --feed-scale K).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --run  # rtctl without the test tools (scripts/test.sh adds them)
args=()
speed=quick
for a in "$@"; do
  case "$a" in
    --faithful) speed=faithful ;;
    --quick | --feed-scale | --feed-scale=*) speed=given; args+=("$a") ;;
    *) args+=("$a") ;;
  esac
done
if [ "$speed" = quick ]; then
  args=(--quick "${args[@]}")
fi
exec .venv/bin/rtctl demo "${args[@]}"
