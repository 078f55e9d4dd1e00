#!/usr/bin/env bash
# The test suite on a core-only install: a fresh venv (no system packages) with
# softcath's core (numpy, scipy) and the test runner only. The extras' tests
# skip, naming the extra; everything else must pass (pytest's exit status).
#   bash scripts/test-core.sh [pytest args]      (PYTHON=... to choose the interpreter)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

echo "test-core: a core-only venv in $work"
"$PYTHON" -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --quiet -e . pytest hypothesis pytest-timeout
missing=$("$work/venv/bin/python" - <<'PY'
from softcath.extras import EXTRAS, missing_modules
print(" ".join(sorted(e for e in EXTRAS if missing_modules(e))))
PY
)
echo "test-core: extras not installed (their tests skip): ${missing:-none}"
# A skip is expected here: SOFTCATH_NO_SKIP must not be set for this run.
env -u SOFTCATH_NO_SKIP "$work/venv/bin/python" -m pytest -q -p no:cacheprovider "$@"
