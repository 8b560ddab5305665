#!/usr/bin/env bash
# mypy and the import contracts (pyproject.toml, [tool.importlinter]) over the installed package
# layout. drivers/ and sim/ are installed as rtctl.drivers and rtctl.sim (setuptools package-dir),
# which neither tool can see through an editable install, so both check a tree of symlinks shaped
# like the installed package.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
tree="$(mktemp -d)"
trap 'rm -rf "$tree"' EXIT
mkdir "$tree/rtctl"
for entry in "$root"/rtctl/*; do ln -s "$entry" "$tree/rtctl/$(basename "$entry")"; done
ln -s "$root/drivers" "$tree/rtctl/drivers"
ln -s "$root/sim" "$tree/rtctl/sim"
cd "$tree"
"$root/.venv/bin/mypy" --config-file "$root/pyproject.toml" --cache-dir "$root/.mypy_cache" -p rtctl \
  | sed "s#^rtctl/drivers/#drivers/#; s#^rtctl/sim/#sim/#"
[ "${PIPESTATUS[0]}" = 0 ] || exit 1
# The tree first on the path, so the contracts are checked on this checkout, not the editable one.
PYTHONPATH="$tree" "$root/.venv/bin/lint-imports" --no-cache "$root/pyproject.toml" \
  | sed -n '/^Analyzed/,$p'
exit "${PIPESTATUS[0]}"
