#!/usr/bin/env bash
# Build softcath's wheel, install it core-only (numpy + scipy) into a fresh venv
# without the system's packages, and check what a user of that install sees:
# the core commands work, every missing extra is named before work starts, and
# `softcath hil` builds the firmware it ships into the user's cache directory.
#   bash scripts/check-wheel.sh            (PYTHON=... to choose the interpreter)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

echo "check-wheel: building the wheel"
"$PYTHON" -m pip wheel --quiet --no-deps --wheel-dir "$work/dist" .
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --quiet "$work"/dist/softcath-*.whl
echo "check-wheel: installed $(basename "$work"/dist/softcath-*.whl) core-only"
cd "$work"   # away from the checkout, so nothing can be read from it
SOFTCATH_CACHE_DIR="$work/cache" "$work/venv/bin/python" "$OLDPWD/scripts/check_wheel.py"
